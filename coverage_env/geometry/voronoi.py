"""Moments of the Voronoi cells (∩ sensors) and the Voronoi-neighbour graph (`cell_moments`),
and full-information Lloyd descent (`lloyd_iterations`), on B configurations."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from coverage_env.geometry.candidates import _grid, _owners
from coverage_env.geometry.cells import _cell, _cell_bounds, _cell_workspace, _polygon, _reset_bounds, _row_interval
from coverage_env.geometry.dispatch import _raster_slots, _run_kernel, _start_threads, _take
from coverage_env.geometry.raster import _edge, _raster_box, _raster_shape, _row_integrals

# Per robot, the kernel writes these columns of its output row.
_MASS, _CX, _CY, _MASS_FULL, _CX_FULL, _CY_FULL, _COST = range(7)
_COLUMNS = 7
# A row interval holding less than this fraction of its row's mass is below the rounding of the
# prefix tables (its moments would be noise) and is dropped.
_NEGLIGIBLE = 1e-12


@dataclass(frozen=True)
class CellMoments:
    """Moments of every robot's cell, for B configurations of N robots.

    Attributes:
        mass: (B, N) m_i(r) = ∫ φ over V_i ∩ A_i(r).
        centroid: (B, N, 2) c_i(r); equals p_i where the mass is zero.
        mass_full: (B, N) ∫ φ over the whole Voronoi cell V_i (r = ∞).
        centroid_full: (B, N, 2) centroid of the whole cell.
        cost: (B, N) ∫_{V_i} ||p_i - q||² φ(q) dq; the coverage reward is J = -cost.sum(-1).
        adjacency: (B, N, N) bool, the Voronoi-neighbour (Delaunay) graph, symmetric; None when
            `cell_moments` was called with ``graph=False``.
    """

    mass: np.ndarray
    centroid: np.ndarray
    mass_full: np.ndarray
    centroid_full: np.ndarray
    cost: np.ndarray
    adjacency: np.ndarray | None

    @property
    def reward(self) -> np.ndarray:
        """(B,) the coverage reward J(p) = -Σ_i cost_i."""
        return -self.cost.sum(axis=-1)


def cell_moments(
    positions: np.ndarray,
    tables: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    sensing_radius: float,
    slots: np.ndarray | None = None,
    graph: bool = True,
    square: bool = False,
) -> CellMoments:
    """Moments of the Voronoi cells of `positions` (B, N, 2) on the density rasters.

    Args:
        positions: (B, N, 2) finite robot positions (a (N, 2) array is treated as B = 1).
        tables: (S, *density.table_shape(nx, ny)) row tables of S density rasters (`density.row_tables`).
        origin, resolution: the raster's lower-left corner and pixel side.
        sensing_radius: r of the disks for `mass` and `centroid` (math.inf for none).
        slots: (B,) which of the S rasters each configuration uses; default: raster b for
            configuration b when S == B, raster 0 for all when S == 1.
        graph: whether to compute the Voronoi-neighbour graph. Without it (``adjacency`` is None)
            each cell is clipped inside the domain's bounds only, which is faster.
        square: the sensor is the axis-aligned square of side 2 · `sensing_radius` centred on
            each robot (CoverageControl's window) instead of the disk: on row x_k it adds the
            interval [p_y - s/2, p_y + s/2] where |x_k - p_x| <= s/2.
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    single = positions.ndim == 2
    if single:
        positions = positions[None]
    batch, n_robots = positions.shape[:2]
    slots = _raster_slots(slots, batch, tables.shape[0])
    out = np.empty((batch, n_robots, _COLUMNS))
    adjacency = np.zeros((batch, n_robots, n_robots), dtype=np.bool_)
    arguments = (positions, slots, tables, float(origin[0]), float(origin[1]), float(resolution),
                 float(sensing_radius), bool(graph), out, adjacency, bool(square))
    _run_kernel(_batch_serial, _single_large, _batch_parallel, arguments, batch,
                n_robots * tables.shape[2] if batch == 1 else None)
    moments = CellMoments(
        mass=out[..., _MASS],
        centroid=out[..., _CX:_CY + 1],
        mass_full=out[..., _MASS_FULL],
        centroid_full=out[..., _CX_FULL:_CY_FULL + 1],
        cost=out[..., _COST],
        adjacency=adjacency if graph else None,
    )
    if single:
        moments = CellMoments(*(None if getattr(moments, f) is None else getattr(moments, f)[0]
                                for f in moments.__dataclass_fields__))
    return moments


def lloyd_iterations(
    starts: np.ndarray,
    tables: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    max_iterations: int,
    tolerance: float,
    slots: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Full-information Lloyd iterations p <- c(p) (whole Voronoi cells, r = ∞) on B configurations.

    Each configuration iterates on its own, in one compiled loop (each thread takes the next
    configuration left), until its largest coordinate step max_i ||p_i - c_i||_∞ falls below `tolerance`
    (that last step is taken) or after `max_iterations`. The centroids are those `cell_moments`
    computes, bit for bit; no graph and no costs are computed.

    Args:
        starts: (B, N, 2) finite initial configurations.
        tables, origin, resolution, slots: as for `cell_moments`.
        max_iterations: the most iterations per configuration (>= 0).
        tolerance: the step below which a configuration stops (0: always `max_iterations`).

    Returns:
        The final configurations (B, N, 2) and the iterations each ran (B,).
    """
    positions = np.array(starts, dtype=np.float64)
    if positions.ndim != 3 or positions.shape[-1] != 2:
        raise ValueError(f"starts must be (B, N, 2), got {positions.shape}")
    if max_iterations < 0:
        raise ValueError(f"max_iterations={max_iterations}: must be >= 0")
    batch = positions.shape[0]
    slots = _raster_slots(slots, batch, tables.shape[0])
    iterations = np.zeros(batch, dtype=np.int64)
    _start_threads()
    _lloyd_batch(positions, slots, tables, float(origin[0]), float(origin[1]), float(resolution), int(max_iterations),
                 float(tolerance), iterations, numba.get_num_threads())  # not callable in a cached kernel
    return positions, iterations


@numba.njit(cache=True)
def _one_configuration(p, table, x0, y0, h, radius, graph, out, adjacency, square=False):
    n = p.shape[0]
    nx, box = _raster_box(table, x0, y0, h)
    owner = _owners(p)
    grid = _grid(p)
    acc = np.zeros((n, _COLUMNS))
    coincident = _any_coincident(owner)
    _robots(p, table, x0, y0, h, radius, graph, nx, box, owner, grid, adjacency, acc, square, 0, 1, True,
            not coincident)
    if graph and coincident:
        _link_coincident(owner, adjacency)
    _finish(p, h, radius, acc, out)


@numba.njit(cache=True)
def _robots(p, table, x0, y0, h, radius, graph, nx, box, owner, grid, adjacency, acc, square, first, stride,
            with_cost=True, mirror=False):
    """Clip and integrate the cells of robots `first`, `first` + `stride`, ... (one workspace)."""
    n = p.shape[0]
    work = _cell_workspace(n)
    bounds = _cell_bounds(n)
    rows = (np.empty(nx), np.empty(nx))
    for i in range(first, n, stride):
        _reset_bounds(bounds)
        _cell(i, p, grid, nx, box, h, graph, owner, work, bounds, adjacency, np.inf, mirror)
        _integrate_cell(i, p, table, x0, y0, h, radius, bounds, acc[i], with_cost, square, rows)


@numba.njit(cache=True)
def _lloyd_one(p, table, x0, y0, h, max_iterations, tolerance):
    """Lloyd iterations on one configuration `p`, in place; returns how many ran."""
    n = p.shape[0]
    nx, box = _raster_box(table, x0, y0, h)
    no_graph = np.zeros((1, 1), dtype=np.bool_)
    acc = np.empty((n, _COLUMNS))
    out = np.empty((n, _COLUMNS))
    for iteration in range(max_iterations):
        acc[:] = 0.0
        _robots(p, table, x0, y0, h, np.inf, False, nx, box, _owners(p), _grid(p), no_graph, acc, False, 0, 1, False)
        _finish(p, h, np.inf, acc, out)
        step = 0.0
        for i in range(n):
            for axis, column in ((0, _CX_FULL), (1, _CY_FULL)):
                step = max(step, abs(out[i, column] - p[i, axis]))
                p[i, axis] = out[i, column]
        if step < tolerance:
            return iteration + 1
    return max_iterations


@numba.njit(cache=True, parallel=True)
def _lloyd_batch(positions, slots, tables, x0, y0, h, max_iterations, tolerance, iterations, threads):
    """Each thread takes the next configuration not yet taken until none is left: runs differ in
    length (a try stops when it has converged), so a fixed share per thread would leave threads idle."""
    taken = np.zeros(1, dtype=np.int64)
    for _ in numba.prange(threads):
        b = _take(taken)
        while b < positions.shape[0]:
            iterations[b] = _lloyd_one(positions[b], tables[slots[b]], x0, y0, h, max_iterations, tolerance)
            b = _take(taken)


@numba.njit(cache=True, parallel=True)
def _one_large_configuration(p, table, x0, y0, h, radius, graph, out, adjacency, threads, square=False):
    """`_one_configuration` with its robots spread over `threads` threads (one big configuration):
    thread t makes and integrates the cells of robots t, t + threads, ..., each as the serial loop
    does."""
    n = p.shape[0]
    nx, box = _raster_box(table, x0, y0, h)
    owner = _owners(p)
    grid = _grid(p)
    acc = np.zeros((n, _COLUMNS))
    stride = max(1, min(threads, n))
    coincident = _any_coincident(owner)
    for t in numba.prange(stride):
        _robots(p, table, x0, y0, h, radius, graph, nx, box, owner, grid, adjacency, acc, square, t, stride, True,
                not coincident)
    if graph and coincident:
        _link_coincident(owner, adjacency)
    _finish(p, h, radius, acc, out)


@numba.njit(cache=True)
def _any_coincident(owner):
    """Whether two robots share a position (some robot is not its own owner)."""
    for i in range(owner.shape[0]):
        if owner[i] != i:
            return True
    return False


@numba.njit(cache=True)
def _link_coincident(owner, adjacency):
    """Symmetrize the graph of a team with coincident robots (without, `_cell` mirrors its edges);
    robots at one position share their neighbours and are linked."""
    n = owner.shape[0]
    for i in range(n):
        if owner[i] != i:
            for k in range(n):
                adjacency[owner[i], k] = adjacency[owner[i], k] or adjacency[i, k]
    for i in range(n):  # row by row (a column walk misses the cache at every step)
        row = adjacency[i]
        for j in range(n):
            if row[j]:
                adjacency[j, i] = True
    for i in range(n):
        if owner[i] != i:
            for j in range(n):
                if j != i and owner[j] == owner[i]:
                    adjacency[i, j] = True
                    adjacency[j, i] = True
    for i in range(n):
        if owner[i] != i:
            for k in range(n):
                if k != i:
                    shared = adjacency[owner[i], k] or k == owner[i]
                    adjacency[i, k] = shared
                    adjacency[k, i] = shared
        adjacency[i, i] = False


@numba.njit(cache=True)
def _integrate_cell(i, p, table, x0, y0, h, radius, bounds, acc, with_cost, square, rows):
    """Add the moments of robot i's cell (`bounds`) over its rows to its row `acc` (the cost only
    `with_cost`); the sensor is the disk of `radius`, or with `square` the square of half side
    `radius`. `rows` is scratch of the raster's row count (two arrays)."""
    inv_h = 1.0 / h
    limited = radius < np.inf
    last_edge = _raster_shape(table)[1]  # ny
    last = last_edge - 1
    y1 = y0 + last_edge * h
    row_variance = h * h / 12.0
    # The cell's row intervals are found in a loop of their own, then integrated: the same sums in
    # the same order as one loop doing both, which ran slower.
    lows, highs = rows
    k_first, k_last = bounds[0][0], bounds[0][1]
    px = p[i, 0]
    py = p[i, 1]
    mass_full = x_full = y_full = cost = 0.0
    mass = x_moment = y_moment = 0.0
    for k in range(k_first, k_last + 1):
        lows[k], highs[k] = _row_interval(x0 + (k + 0.5) * h, y0, y1, bounds)
    for k in range(k_first, k_last + 1):
        xc = x0 + (k + 0.5) * h
        low = lows[k]
        high = highs[k]
        if not low < high:
            continue
        negligible = _NEGLIGIBLE * _edge(table, k, last_edge)[0]
        a0, a1, a2 = _row_integrals(table, k, low, y0, h, inv_h, last)
        b0, b1, b2 = _row_integrals(table, k, high, y0, h, inv_h, last)
        m0 = b0 - a0
        if m0 <= negligible:
            continue
        m1 = b1 - a1
        ddx = xc - px
        mass_full += m0
        x_full += xc * m0
        y_full += m1
        if with_cost:
            cost += (ddx * ddx + row_variance) * m0 + (b2 - a2) - 2.0 * py * m1 + py * py * m0
        if limited and (abs(ddx) <= radius if square else ddx * ddx <= radius * radius):
            half = radius if square else np.sqrt(radius * radius - ddx * ddx)
            d_low = max(low, py - half)
            d_high = min(high, py + half)
            if d_low < d_high:
                c0, c1, _ = _row_integrals(table, k, d_low, y0, h, inv_h, last)
                e0, e1, _ = _row_integrals(table, k, d_high, y0, h, inv_h, last)
                if e0 - c0 > negligible:
                    mass += e0 - c0
                    x_moment += xc * (e0 - c0)
                    y_moment += e1 - c1
    acc[_MASS_FULL] += mass_full
    acc[_CX_FULL] += x_full
    acc[_CY_FULL] += y_full
    acc[_COST] += cost
    acc[_MASS] += mass
    acc[_CX] += x_moment
    acc[_CY] += y_moment


@numba.njit(cache=True)
def _finish(p, h, radius, acc, out):
    """Turn accumulated row sums into masses, centroids (p where empty) and costs."""
    limited = radius < np.inf
    for i in range(p.shape[0]):
        if not limited:
            acc[i, _MASS] = acc[i, _MASS_FULL]
            acc[i, _CX] = acc[i, _CX_FULL]
            acc[i, _CY] = acc[i, _CY_FULL]
        for mass, cx, cy in ((_MASS, _CX, _CY), (_MASS_FULL, _CX_FULL, _CY_FULL)):
            m = acc[i, mass] * h
            out[i, mass] = m
            out[i, cx] = acc[i, cx] / acc[i, mass] if m > 0.0 else p[i, 0]
            out[i, cy] = acc[i, cy] / acc[i, mass] if m > 0.0 else p[i, 1]
        out[i, _COST] = max(acc[i, _COST] * h, 0.0)


@numba.njit(cache=True)
def _batch_serial(positions, slots, tables, x0, y0, h, radius, graph, out, adjacency, square=False):
    for b in range(positions.shape[0]):
        _one_configuration(positions[b], tables[slots[b]], x0, y0, h, radius, graph, out[b], adjacency[b], square)


@numba.njit(cache=True, parallel=True)
def _batch_parallel(positions, slots, tables, x0, y0, h, radius, graph, out, adjacency, square=False):
    for b in numba.prange(positions.shape[0]):
        _one_configuration(positions[b], tables[slots[b]], x0, y0, h, radius, graph, out[b], adjacency[b], square)


@numba.njit(cache=True)
def _single_large(positions, slots, tables, x0, y0, h, radius, graph, out, adjacency, square, threads):
    _one_large_configuration(positions[0], tables[slots[0]], x0, y0, h, radius, graph, out[0], adjacency[0],
                             threads, square)


def cell_polygons(positions: np.ndarray, bounds) -> list[np.ndarray | None]:
    """The Voronoi cells of `positions` (N, 2) within the box `bounds` = (x0, y0, x1, y1), each a
    (V, 2) convex polygon clipped by the kernel's own routine (`cells._polygon`); None for a robot
    that a coincident lower index owns (the kernel's tie rule). For drawing: O(N²)."""
    p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
    x0, y0, x1, y1 = (float(b) for b in bounds)
    counts, xs, ys = _polygons(p, x0, y0, x1, y1, _owners(p))
    return [np.stack([xs[i, :c], ys[i, :c]], axis=1) if c else None for i, c in enumerate(counts.tolist())]


@numba.njit(cache=True)
def _polygons(p, x0, y0, x1, y1, owner):
    """Every robot's `_polygon`: vertex counts (N,) and coordinates (N, N + 4) each."""
    n = p.shape[0]
    counts = np.zeros(n, np.int64)
    xs = np.zeros((n, n + 4))
    ys = np.zeros((n, n + 4))
    for i in range(n):
        count, cx, cy = _polygon(i, p, x0, y0, x1, y1, owner)
        counts[i] = count
        xs[i, :count] = cx[:count]
        ys[i, :count] = cy[:count]
    return counts, xs, ys
