"""LPAC's perception input per robot (`local_maps`): its explored map, the robots in
communication range, the boundary and the explored share, pooled."""

from __future__ import annotations

import numba
import numpy as np

from coverage_env.geometry.dispatch import _run_kernel

#: Channels of `CoverageSim.map_observations`: explored map, neighbours' Δx and Δy, boundary,
#: explored share.
MAP_CHANNELS = 5


def local_maps(positions: np.ndarray, sums: np.ndarray, intervals: np.ndarray, counts: np.ndarray,
               unknown: np.ndarray, scale: np.ndarray, origin: tuple[float, float], resolution: float, window: int,
               pooled: int, comm_radius: float) -> np.ndarray:
    """LPAC's perception input per robot, pooled to `pooled` x `pooled`: (B, N, `MAP_CHANNELS`,
    pooled, pooled) float32, the channels of `CoverageSim.map_observations`.

    For robot i of env b, in the `window`-pixel square around its nearest grid point (as
    `window_bounds`): 0, its explored map (φ on set i of ``intervals[b]``, ``unknown[b]``
    elsewhere, 0 outside the raster) times ``scale[b]``, averaged over blocks of (window /
    pooled)² pixels (CoverageControl's ``GetRobotLocalMap``); 1 and 2, the robots within
    `comm_radius`: at cell round(Δ · pooled / (2 R h) + pooled / 2 - h / 2) the sum of their Δx / R
    and Δy / R (its ``GetCommunicationMaps``); 3, the fraction of each block outside the raster
    (its ``GetRobotObstacleMap``: 1 outside, 0 inside); 4, the fraction of each block explored.

    φ over explored pixels comes from ``sums[b]`` (or ``sums[0]`` for all), the summed-area tables
    of `density.pixel_sums`: consecutive raster rows of a row of blocks that hold the same explored
    runs (the common case: windows are squares) are summed together, two look-ups per run and
    block boundary.
    """
    if pooled < 1 or window < pooled or window % pooled:
        raise ValueError(f"local maps need a window of whole blocks: window={window} pixels is not a multiple of "
                         f"pooled={pooled} (CoverageConfig: local_map_size in pixels, obs_map_size)")
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    batch, n = positions.shape[:2]
    maps = np.zeros((batch, n, MAP_CHANNELS, pooled, pooled), dtype=np.float32)
    arguments = (positions, sums, intervals, counts, np.asarray(unknown, dtype=np.float64),
                 np.asarray(scale, dtype=np.float64), float(origin[0]), float(origin[1]), float(resolution), int(window),
                 int(pooled), maps)
    _run_kernel(_local_maps, _local_maps_spread, None, arguments, batch, batch * n * window)
    _neighbour_maps(positions, float(comm_radius), float(resolution), maps)
    return maps


@numba.njit(cache=True)
def _neighbour_maps(positions, radius, h, maps):
    """Channels 1 and 2 of `local_maps`."""
    pooled = maps.shape[3]
    for b in range(positions.shape[0]):
        for i in range(positions.shape[1]):
            for j in range(positions.shape[1]):
                dx = positions[b, j, 0] - positions[b, i, 0]
                dy = positions[b, j, 1] - positions[b, i, 1]
                if j == i or not np.sqrt(dx * dx + dy * dy) < radius:
                    continue
                cx = min(max(int(np.rint(dx * pooled / (radius * h * 2.0) + (pooled / 2.0 - h / 2.0))), 0), pooled - 1)
                cy = min(max(int(np.rint(dy * pooled / (radius * h * 2.0) + (pooled / 2.0 - h / 2.0))), 0), pooled - 1)
                maps[b, i, 1, cx, cy] += np.float32(dx / radius)
                maps[b, i, 2, cx, cy] += np.float32(dy / radius)


@numba.njit(cache=True, inline="always")
def _equal_rows(runs, counts, k, m, y_low, y_high):
    """Whether raster rows k and m hold the same explored runs within [y_low, y_high)."""
    if counts[k] == counts[m]:  # the same runs everywhere (the common case)
        a = 0
        while a < counts[k] and runs[k, a, 0] == runs[m, a, 0] and runs[k, a, 1] == runs[m, a, 1]:
            a += 1
        if a == counts[k]:
            return True
    a = b = 0
    while True:
        while a < counts[k] and (runs[k, a, 1] <= y_low or runs[k, a, 0] >= y_high):
            a += 1
        while b < counts[m] and (runs[m, b, 1] <= y_low or runs[m, b, 0] >= y_high):
            b += 1
        if a == counts[k] or b == counts[m]:
            return a == counts[k] and b == counts[m]
        if (max(y_low, runs[k, a, 0]) != max(y_low, runs[m, b, 0])
                or min(y_high, runs[k, a, 1]) != min(y_high, runs[m, b, 1])):
            return False
        a += 1
        b += 1


@numba.njit(cache=True, inline="always")
def _add_runs(sums, runs, count, k0, k1, y_low, y_high, gy, factor, phi_row, explored_row):
    """Add φ and the explored pixel count of rows [k0, k1), which all hold `runs[:count]`, to
    one row of blocks (`phi_row`, `explored_row`, indexed by block column)."""
    rows = k1 - k0
    for a in range(count):
        start = max(y_low, int(runs[a, 0]))
        stop = min(y_high, int(runs[a, 1]))
        if start >= stop:
            continue
        lo = start
        below = sums[k1, lo] - sums[k0, lo]
        for c in range((start - gy) // factor, (stop - 1 - gy) // factor + 1):
            hi = min(stop, gy + (c + 1) * factor)
            above = sums[k1, hi] - sums[k0, hi]
            phi_row[c] += max(above - below, 0.0)  # φ >= 0; the differences can round below 0
            explored_row[c] += (hi - lo) * rows
            lo = hi
            below = above


@numba.njit(cache=True, parallel=True)
def _local_maps_spread(positions, sums, intervals, counts, unknown, scale, x0, y0, h, window, pooled, maps, threads):
    """`_local_maps` with the (B · N) robots spread over `threads` threads."""
    stride = max(1, min(threads, positions.shape[0] * positions.shape[1]))
    for t in numba.prange(stride):
        _local_maps(positions, sums, intervals, counts, unknown, scale, x0, y0, h, window, pooled, maps, t, stride)


@numba.njit(cache=True)
def _local_maps(positions, sums, intervals, counts, unknown, scale, x0, y0, h, window, pooled, maps, first=0,
                stride=1):
    """Channels 0, 3 and 4 of `local_maps` for robots `first`, `first` + `stride`, ... of the
    (B · N), sharing one scratch."""
    batch, n = positions.shape[:2]
    scratch = (np.zeros((pooled, pooled)), np.zeros((pooled, pooled)), np.zeros(pooled), np.zeros(pooled))
    for robot in range(first, batch * n, stride):
        b, i = robot // n, robot % n
        _local_map(positions[b, i], sums[b if sums.shape[0] > 1 else 0], intervals[b, i], counts[b, i], unknown[b],
                   scale[b], x0, y0, h, window, pooled, maps[b, i], *scratch)


@numba.njit(cache=True)
def _local_map(position, summed, runs, row_counts, unknown, scale, x0, y0, h, window, pooled, out, phi, explored,
               rows_inside, columns_inside):
    """One robot's channels 0, 3 and 4 into `out`; `phi` ... `columns_inside` are scratch."""
    nx, ny = summed.shape[0] - 1, summed.shape[1] - 1
    factor = window // pooled
    half = window // 2
    area = factor * factor
    phi[:] = 0.0
    explored[:] = 0.0
    rows_inside[:] = 0.0
    gx = int(np.floor((position[0] - x0) / h + 0.5)) - half
    gy = int(np.floor((position[1] - y0) / h + 0.5)) - half
    for c in range(pooled):
        columns_inside[c] = max(0, min(ny, gy + (c + 1) * factor) - max(0, gy + c * factor))
    y_low, y_high = max(0, gy), min(ny, gy + window)
    for br in range(pooled):
        k0, k1 = max(0, gx + br * factor), min(nx, gx + (br + 1) * factor)
        if k0 >= k1:
            continue
        rows_inside[br] = k1 - k0
        k = k0
        while k < k1:  # stretches of rows with the same runs, each summed at once
            stop = k + 1
            while stop < k1 and _equal_rows(runs, row_counts, k, stop, y_low, y_high):
                stop += 1
            _add_runs(summed, runs[k], row_counts[k], k, stop, y_low, y_high, gy, factor, phi[br], explored[br])
            k = stop
    for br in range(pooled):
        for c in range(pooled):
            inside = rows_inside[br] * columns_inside[c]
            out[0, br, c] = (phi[br, c] + unknown * (inside - explored[br, c])) * scale / area
            out[3, br, c] = 1.0 - inside / area
            out[4, br, c] = explored[br, c] / area
