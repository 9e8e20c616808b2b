"""Slow, independent references for the geometry kernel (`coverage_env.geometry.cell_moments`).

Two references, both written without the kernel's machinery (no polygon clipping, no Delaunay
pruning, no prefix-table look-ups):

* `pixel_moments`: brute-force per-pixel labelling. Every pixel centre q goes to the nearest robot
  (np.argmin: ties to the lower index) and counts with weight φ h² for mass and centroid when
  ||q - p_i|| <= r. The cost uses the exact integral of ||p_i - q||² over the pixel square,
  φ (||p_i - q||² h² + h⁴ / 6). It converges to the continuum moments as h -> 0, with an O(h)
  error per unit of cell boundary from the all-or-nothing labelling.
* `row_moments`: the same discretization the kernel documents, evaluated by brute force. On every
  raster row (x = the row centre x_k) the cell V_i ∩ disk is the interval cut out by all N - 1
  bisector inequalities, the disk chord and the box; φ is integrated exactly over it (φ is piecewise
  constant along the row). This has no quantization error of its own, so the kernel must match it
  to rounding error, and `boundary_pixel_mass` gives a rigorous bound on how far the per-pixel
  labelling can be from it.

Tie rules shared by both: coincident robots leave the cell to the lowest index, the others get
mass 0 and centroid = own position. `row_moments` also gives a row whose centre lies exactly on a
vertical bisector to the lower index only (the per-pixel labelling does the same via argmin).
"""

from __future__ import annotations

import numpy as np

from coverage_env.domain import Domain


def pixel_moments(positions, phi, domain: Domain, sensing_radius: float):
    """Per-pixel brute force: (mass, centroid, mass_full, centroid_full, cost) of every cell."""
    p = np.asarray(positions, dtype=float)
    h = domain.resolution
    q = domain.pixel_centres().reshape(-1, 2)
    w = np.asarray(phi, dtype=float).reshape(-1) * h * h
    d2 = ((q[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1)
    owner = np.argmin(d2, axis=1)
    n = len(p)
    mass, mass_full, cost = np.zeros(n), np.zeros(n), np.zeros(n)
    centroid, centroid_full = p.copy(), p.copy()
    for i in range(n):
        cell = owner == i
        disk = cell & (d2[:, i] <= sensing_radius**2)
        for selected, m, c in ((cell, mass_full, centroid_full), (disk, mass, centroid)):
            m[i] = w[selected].sum()
            if m[i] > 0:
                c[i] = (w[selected, None] * q[selected]).sum(axis=0) / m[i]
        cost[i] = (w[cell] * (d2[cell, i] + h * h / 6.0)).sum()
    return mass, centroid, mass_full, centroid_full, cost


def row_intervals(positions, domain: Domain, sensing_radius: float):
    """(low, high), each (2, N, nx): on row k the cell of robot i is [low, high] along y.

    Index 0 is the Voronoi cell ∩ disk, index 1 the whole Voronoi cell; empty where low >= high.
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    h = domain.resolution
    x0, y0, _, y1 = domain.bounds
    xk = x0 + (np.arange(domain.shape[0]) + 0.5) * h
    low = np.full((n, len(xk)), y0)
    high = np.full((n, len(xk)), y1)
    index = np.arange(n)
    for i in range(n):  # all robots j at once, for every row
        coincident = np.all(p == p[i], axis=1) & (index != i)
        if np.any(coincident & (index < i)):  # the lower index owns the cell
            high[i] = -np.inf
        j = np.flatnonzero(~coincident & (index != i))
        # ||q - p_i|| <= ||q - p_j||  <=>  (p_j - p_i) · (q - m) <= 0, m the midpoint,
        # i.e. dy (y - m_y) <= -dx (x_k - m_x) on row k (this form keeps close pairs accurate)
        dx, dy = (p[j] - p[i]).T
        mx, my = (0.5 * (p[i] + p[j])).T
        rhs = -dx[:, None] * (xk[None, :] - mx[:, None])
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):  # a subnormal dy: ±inf, still right
            bound = my[:, None] + rhs / dy[:, None]
        high[i] = np.minimum(high[i], bound[dy > 0].min(axis=0, initial=np.inf))
        low[i] = np.maximum(low[i], bound[dy < 0].max(axis=0, initial=-np.inf))
        # vertical bisector: the whole row is in or out; a row exactly on it (in floating point, as
        # the kernel decides) goes to the lower index
        vertical = dy == 0
        rhs, lower_index = rhs[vertical], (j[vertical] < i)[:, None]
        tie = rhs == 0
        out = np.where(lower_index, (rhs < 0) | tie, (rhs < 0) & ~tie)
        high[i] = np.where(out.any(axis=0), -np.inf, high[i])
    half = np.sqrt(np.maximum(sensing_radius**2 - (xk[None, :] - p[:, :1]) ** 2, 0.0))
    reached = np.abs(xk[None, :] - p[:, :1]) <= sensing_radius
    disk_low = np.where(reached, np.maximum(low, p[:, 1:] - half), np.inf)
    disk_high = np.where(reached, np.minimum(high, p[:, 1:] + half), -np.inf)
    return np.stack([disk_low, low]), np.stack([disk_high, high])


def row_moments(positions, phi, domain: Domain, sensing_radius: float):
    """The kernel's discretization by brute force: (mass, centroid, mass_full, centroid_full, cost).

    The cost adds the variance h²/12 of x across the pixel row, as the kernel documents.
    """
    p = np.asarray(positions, dtype=float)
    h = domain.resolution
    x0, y0, _, _ = domain.bounds
    nx, ny = domain.shape
    xk = x0 + (np.arange(nx) + 0.5) * h
    edges = y0 + np.arange(ny + 1) * h
    phi = np.asarray(phi, dtype=float)
    low, high = row_intervals(p, domain, sensing_radius)
    low = np.clip(low, edges[0], edges[-1])
    high = np.clip(high, edges[0], edges[-1])
    high = np.maximum(high, low)

    def integral(power, y):
        """(2, N, nx): ∫ from the row's start to y of y^power φ(x_k, y) dy."""
        k = np.broadcast_to(np.arange(nx), y.shape)
        j = np.clip(np.floor((y - y0) / h).astype(np.int64), 0, ny - 1)
        lo = edges[j]
        per_pixel = phi * ((edges[1:] ** (power + 1) - edges[:-1] ** (power + 1)) / (power + 1))[None, :]
        before = np.concatenate([np.zeros((nx, 1)), np.cumsum(per_pixel, axis=1)], axis=1)
        return before[k, j] + phi[k, j] * (y ** (power + 1) - lo ** (power + 1)) / (power + 1)

    m0 = (integral(0, high) - integral(0, low)) * h  # (2, N, nx)
    m1 = (integral(1, high) - integral(1, low)) * h
    m2 = (integral(2, high) - integral(2, low)) * h
    mass = m0.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (m0 * xk).sum(axis=-1) / mass
        cy = m1.sum(axis=-1) / mass
    centroid = np.where((mass > 0)[..., None], np.stack([cx, cy], axis=-1), p[None])
    ddx2 = (xk[None, :] - p[:, :1]) ** 2 + h * h / 12.0
    full = 1
    cost = (ddx2 * m0[full] + m2[full] - 2.0 * p[:, 1:] * m1[full] + p[:, 1:] ** 2 * m0[full]).sum(axis=-1)
    return mass[0], centroid[0], mass[1], centroid[1], cost


def boundary_pixel_mass(positions, phi, domain: Domain, sensing_radius: float):
    """(N,) bound on |pixel_moments mass - row_moments mass| of every cell (∩ disk).

    On row k the labelling and the row integral agree on every pixel except the (at most two) that
    hold an end of the cell's interval. Such a pixel is labelled in iff its centre is in the
    interval; with one end inside it the two differ by at most half its mass, φ h² / 2 (with both
    ends inside by at most its mass, which the two half-masses still bound). A row whose centre
    lies on a vertical bisector (robots at equal y) up to rounding may go to either robot in the
    labelling, which computes pixel centres by other floating-point operations: its whole mass is
    added to both robots' bounds.
    """
    h = domain.resolution
    y0 = domain.bounds[1]
    ny = domain.shape[1]
    low, high = row_intervals(positions, domain, sensing_radius)
    low, high = low[0], high[0]
    nonempty = high >= low
    k = np.broadcast_to(np.arange(domain.shape[0]), low.shape)
    bound = np.zeros(len(low))
    for end in (low, high):
        j = np.clip(np.floor((np.clip(end, y0, y0 + ny * h) - y0) / h).astype(np.int64), 0, ny - 1)
        bound += np.where(nonempty, 0.5 * np.asarray(phi)[k, j] * h * h, 0.0).sum(axis=-1)
    p = np.asarray(positions, dtype=float)
    x0, _, x1, _ = domain.bounds
    xk = x0 + (np.arange(domain.shape[0]) + 0.5) * h
    row_mass = np.asarray(phi, dtype=float).sum(axis=1) * h * h
    for i in range(len(p)):
        for j in range(len(p)):
            if j != i and p[i, 1] == p[j, 1] and p[i, 0] != p[j, 0]:
                on = np.abs(xk - 0.5 * (p[i, 0] + p[j, 0])) <= 1e-9 * (x1 - x0)
                bound[i] += row_mass[on].sum()
    return bound
