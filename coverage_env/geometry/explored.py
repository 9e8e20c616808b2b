"""Explored maps: CoverageControl's sensor windows, the explored sets they build, and the
moments of each robot's (local) Voronoi cell on its explored map (`explored_moments`).

A robot's explored set is stored per raster row as a short sorted list of disjoint, non-adjacent
pixel intervals [start, stop) (`explore` adds CoverageControl's sensor window, one interval per
row it covers, merging on insert). Its explored map is φ on the set and a constant u elsewhere,
so the moments of the map over a row interval [a, b] are the shared row tables' integrals of φ
over the explored sub-intervals of [a, b] plus u times the closed-form moments of the rest:
no per-robot tables, and a few bytes per explored run per row of state.
"""

from __future__ import annotations

import numba
import numpy as np

from coverage_env.geometry.candidates import _grid, _owners
from coverage_env.geometry.cells import _cell, _cell_bounds, _cell_workspace, _polygon, _reset_bounds, _row_interval
from coverage_env.geometry.dispatch import _BATCH_THREADS, _raster_slots, _run_kernel
from coverage_env.geometry.raster import _raster_shape, _row_integrals

#: Columns of `explored_moments`' per-robot output: mass, x and y moments (per unit row width),
#: the mean of the cell polygon's vertices and how many there are.
_E_MASS, _E_X, _E_Y, _E_VX, _E_VY, _E_VERTICES = range(6)
#: CoverageControl's kEps (``constants.h``): a cell whose mass is below kEps times the raster's
#: largest pixel mass goes to the mean of its polygon's vertices (``VoronoiCell::
#: ComputeFinalCentroid``, ``CGAL::centroid`` of the vertex range).
ZERO_MASS_FRACTION = 1e-10


def window_bounds(positions: np.ndarray, origin: tuple[float, float], resolution: float, pixels: int,
                  shape: tuple[int, int]) -> np.ndarray:
    """(..., 4) int64 [ix0, ix1, iy0, iy1]: CoverageControl's `pixels`-wide window around each
    position (``MapUtils::ComputeOffsets``): the grid point nearest p, ± pixels / 2, clipped to
    the raster `shape`."""
    positions = np.asarray(positions, dtype=np.float64)
    out = np.empty(positions.shape[:-1] + (4,), dtype=np.int64)
    _window_bounds(positions.reshape(-1, 2), float(origin[0]), float(origin[1]), float(resolution), int(pixels),
                   int(shape[0]), int(shape[1]), out.reshape(-1, 4))
    return out


@numba.njit(cache=True)
def _window_bounds(positions, x0, y0, h, pixels, nx, ny, out):
    for m in range(positions.shape[0]):
        out[m, 0], out[m, 1], out[m, 2], out[m, 3] = _window(positions[m, 0], positions[m, 1], x0, y0, h, pixels, nx, ny)


@numba.njit(cache=True, inline="always")
def _window(px, py, x0, y0, h, pixels, nx, ny):
    """`window_bounds` of one position (px, py) on an nx x ny raster."""
    half = pixels // 2
    gx = int(np.floor((px - x0) / h + 0.5))  # std::round, p >= 0
    gy = int(np.floor((py - y0) / h + 0.5))
    return min(max(gx - half, 0), nx), min(max(gx + half, 0), nx), min(max(gy - half, 0), ny), min(max(gy + half, 0), ny)


def explore(intervals: np.ndarray, counts: np.ndarray, windows: np.ndarray, union: bool = False) -> None:
    """Add the pixel windows (B, M, 4) [ix0, ix1, iy0, iy1] to the explored sets (B, S, nx, K, 2)
    with run counts (B, S, nx), in place: window m of env b goes to set m (S = M), or with `union`
    every window to set 0 (S = 1). The caller leaves room for the inserts (`grow_intervals`)."""
    _explore(intervals, counts, np.ascontiguousarray(windows, dtype=np.int64), bool(union))


def grow_intervals(intervals: np.ndarray, counts: np.ndarray, inserts: int = 1) -> np.ndarray:
    """`intervals` with room for `inserts` more windows in every row (an insert adds at most one
    run to a row): the same array, or one with the capacity doubled until it fits."""
    capacity = intervals.shape[-2]
    needed = int(counts.max()) + inserts if counts.size else 0
    if needed <= capacity:
        return intervals
    while capacity < needed:
        capacity *= 2
    grown = np.zeros(intervals.shape[:-2] + (capacity, 2), dtype=intervals.dtype)
    grown[..., : intervals.shape[-2], :] = intervals
    return grown


def explored_mask(intervals: np.ndarray, counts: np.ndarray, ny: int) -> np.ndarray:
    """(nx, ny) bool raster of one explored set (nx, K, 2) with counts (nx,)."""
    mask = np.zeros((intervals.shape[0], ny), dtype=bool)
    for k in np.flatnonzero(counts):
        for start, stop in intervals[k, : counts[k]]:
            mask[k, start:stop] = True
    return mask


def explored_moments(
    positions: np.ndarray,
    tables: np.ndarray,
    intervals: np.ndarray,
    counts: np.ndarray,
    unknown: np.ndarray,
    origin: tuple[float, float],
    resolution: float,
    own: bool,
    comm_radius: float = np.inf,
    window_pixels: int = 0,
    *,
    peaks: np.ndarray,
    slots: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mass and centroid of every robot's Voronoi cell on an explored map.

    The map of robot i in env b is φ (the row tables ``tables[slots[b]]``) on its explored set and
    ``unknown[b]`` elsewhere. With `own` robot i uses set i of ``intervals[b]`` (its own map),
    otherwise set 0 (one map for all, e.g. the union of the robots' maps).

    Robot i's cell is its Voronoi cell among itself and the robots j with ||p_j - p_i|| <
    `comm_radius`, clipped to CoverageControl's window of `window_pixels` around it
    (``pLocalMapSize``; 0: the whole raster): CoverageControl's DecentralizedCVT (with the defaults
    it is the whole Voronoi cell in the domain, its CentralizedCVT / ClairvoyantCVT cell). Its
    rows are integrated exactly, as in `cell_moments`. A cell whose mass is below
    `ZERO_MASS_FRACTION` of the largest pixel mass of φ gets the mean of its polygon's vertices,
    as CoverageControl's ``ComputeFinalCentroid``; an empty cell, the robot's position.

    `peaks`: the largest φ of each raster, indexed as `tables` (`CoverageSim.peak_density`);
    `slots`: (B,) the raster of each configuration, as in `cell_moments`.

    Returns mass (B, N), in φ's units (∫ over the cell of the map), and centroid (B, N, 2).
    """
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    batch, n = positions.shape[:2]
    slots = _raster_slots(slots, batch, tables.shape[0])
    out = np.zeros((batch, n, 6))
    light = ZERO_MASS_FRACTION * np.asarray(peaks, dtype=np.float64) * resolution**2 / resolution
    arguments = (positions, slots, tables, intervals, counts, np.asarray(unknown, dtype=np.float64), float(origin[0]),
                 float(origin[1]), float(resolution), bool(own), float(comm_radius), int(window_pixels), light, out)
    rows = window_pixels if window_pixels > 0 else tables.shape[2]
    _run_kernel(_explored_serial, _explored_spread, _explored_batch, arguments, batch,
                batch * n * rows if batch < _BATCH_THREADS else None)
    mass = np.empty((batch, n))
    centroid = np.empty((batch, n, 2))
    _explored_centroids(positions, slots, light, float(resolution), out, mass, centroid)
    return mass, centroid


@numba.njit(cache=True)
def _explored_centroids(positions, slots, light, h, out, mass, centroid):
    """Mass and centroid from `_explored_cell`'s sums: the moments' centroid where the mass is at
    least `light` (the kernel's own test), else the polygon's vertex mean, else (an empty cell)
    the position."""
    for b in range(positions.shape[0]):
        for i in range(positions.shape[1]):
            m = out[b, i, _E_MASS]
            mass[b, i] = m * h
            if m >= light[slots[b]]:
                centroid[b, i, 0] = out[b, i, _E_X] / m
                centroid[b, i, 1] = out[b, i, _E_Y] / m
            elif out[b, i, _E_VERTICES] > 0:
                centroid[b, i, 0] = out[b, i, _E_VX]
                centroid[b, i, 1] = out[b, i, _E_VY]
            else:
                centroid[b, i, 0] = positions[b, i, 0]
                centroid[b, i, 1] = positions[b, i, 1]


@numba.njit(cache=True)
def _explore(intervals, counts, windows, union):
    buffer = np.empty((intervals.shape[3] + 1, 2), dtype=np.int64)
    for b in range(windows.shape[0]):
        for m in range(windows.shape[1]):
            ix0, ix1, iy0, iy1 = windows[b, m, 0], windows[b, m, 1], windows[b, m, 2], windows[b, m, 3]
            if iy0 >= iy1:
                continue
            s = 0 if union else m
            for k in range(ix0, ix1):
                _insert(intervals[b, s, k], counts[b, s], k, iy0, iy1, buffer)


@numba.njit(cache=True, inline="always")
def _insert(row, counts, k, start, stop, buffer):
    """Insert [start, stop) into the sorted disjoint runs row[:counts[k]], merging runs that
    overlap or touch it."""
    count = counts[k]
    kept = 0
    placed = False
    for a in range(count):
        s = row[a, 0]
        e = row[a, 1]
        if e < start:  # entirely before (not touching)
            buffer[kept, 0] = s
            buffer[kept, 1] = e
            kept += 1
        elif s > stop:  # entirely after
            if not placed:
                buffer[kept, 0] = start
                buffer[kept, 1] = stop
                kept += 1
                placed = True
            buffer[kept, 0] = s
            buffer[kept, 1] = e
            kept += 1
        else:  # overlaps or touches: absorb
            start = min(start, s)
            stop = max(stop, e)
    if not placed:
        buffer[kept, 0] = start
        buffer[kept, 1] = stop
        kept += 1
    for a in range(kept):
        row[a, 0] = buffer[a, 0]
        row[a, 1] = buffer[a, 1]
    counts[k] = kept


@numba.njit(cache=True, parallel=True)
def _explored_batch(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius, window_pixels,
                    light, out):
    for b in numba.prange(positions.shape[0]):
        _explored_team(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius,
                       window_pixels, light, out, b)


@numba.njit(cache=True, parallel=True)
def _explored_spread(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius,
                     window_pixels, light, out, threads):
    """The robots of each configuration spread over `threads` threads (a few large ones)."""
    stride = max(1, min(threads, positions.shape[1]))
    for b in range(positions.shape[0]):
        for t in numba.prange(stride):
            _explored_team(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius,
                           window_pixels, light, out, b, t, stride)


@numba.njit(cache=True)
def _explored_serial(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius, window_pixels,
                     light, out):
    for b in range(positions.shape[0]):
        _explored_team(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius,
                       window_pixels, light, out, b)


@numba.njit(cache=True)
def _explored_team(positions, slots, tables, intervals, counts, unknown, x0, y0, h, own, comm_radius, window_pixels,
                   light, out, b, first=0, stride=1):
    """`_explored_cell` for robots `first`, `first` + `stride`, ... of configuration b, sharing
    one scratch."""
    n = positions.shape[1]
    p = positions[b]
    table = tables[slots[b]]
    shape = _raster_shape(table)
    work = (_owners(p), _grid(p), _cell_workspace(n), _cell_bounds(n), np.zeros((1, 1), dtype=np.bool_))
    for i in range(first, n, stride):
        s = i if own else 0
        _explored_cell(p, i, table, shape, intervals[b, s], counts[b, s], unknown[b], x0, y0, h,
                       comm_radius, window_pixels, light[slots[b]], out[b, i], work)


@numba.njit(cache=True)
def _explored_cell(p, i, table, shape, runs, run_counts, u, x0, y0, h, comm_radius, window_pixels, light, out, work):
    """Moments (mass, x and y moments, per unit row width) of robot i's local Voronoi cell on its
    explored map, into `out`; where the mass is below `light` (per unit row width) also the mean
    of the cell polygon's vertices and their count. `shape` is the raster's (nx, ny); `work` the
    scratch of `_explored_team`."""
    nx, ny = shape
    owner, grid, cell_work, bounds, no_graph = work
    known = comm_radius * comm_radius  # it knows of the robots closer than the communication range
    # Its window, in pixels of the raster.
    if window_pixels > 0:
        ix0, ix1, iy0, iy1 = _window(p[i, 0], p[i, 1], x0, y0, h, window_pixels, nx, ny)
    else:
        ix0, ix1, iy0, iy1 = 0, nx, 0, ny
    if ix0 >= ix1 or iy0 >= iy1:
        return
    wx0 = x0 + ix0 * h
    wx1 = x0 + ix1 * h
    wy0 = y0 + iy0 * h
    wy1 = y0 + iy1 * h
    _reset_bounds(bounds)
    _cell(i, p, grid, ix1 - ix0, (wx0, wy0, wx1, wy1), h, False, owner, cell_work, bounds, no_graph, known)
    inv_h = 1.0 / h
    mass = xm = ym = 0.0
    for k in range(bounds[0][0], bounds[0][1] + 1):
        xc = wx0 + (k + 0.5) * h
        low, high = _row_interval(xc, wy0, wy1, bounds)
        if not low < high:
            continue
        row_index = k + ix0
        # explored parts: φ from the tables; their area moments
        e0 = e1 = 0.0
        f0 = f1 = 0.0
        for a in range(run_counts[row_index]):
            c = max(low, y0 + runs[row_index, a, 0] * h)
            d = min(high, y0 + runs[row_index, a, 1] * h)
            if c < d:
                c0, c1, _ = _row_integrals(table, row_index, c, y0, h, inv_h, ny - 1)
                d0, d1, _ = _row_integrals(table, row_index, d, y0, h, inv_h, ny - 1)
                f0 += d0 - c0
                f1 += d1 - c1
                e0 += d - c
                e1 += 0.5 * (d * d - c * c)
        t0 = high - low
        t1 = 0.5 * (high * high - low * low)
        m0 = f0 + u * (t0 - e0)
        m1 = f1 + u * (t1 - e1)
        mass += m0
        xm += xc * m0
        ym += m1
    out[_E_MASS] = mass
    out[_E_X] = xm
    out[_E_Y] = ym
    if mass >= light:
        return
    count, xs, ys = _polygon(i, p, wx0, wy0, wx1, wy1, owner, known)
    if count > 0:
        out[_E_VX] = xs[:count].mean()
        out[_E_VY] = ys[:count].mean()
        out[_E_VERTICES] = count
