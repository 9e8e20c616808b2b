"""The other robots of a configuration, nearest first (ties by index), for the clipping of a
cell: a uniform grid over the team walked in rings and ordered by a heap, or for a small team
one insertion sort; and the owner of each position shared by coincident robots."""

from __future__ import annotations

import numba
import numpy as np

# Teams up to this size take their candidates from one insertion sort of all robots, which costs
# less than the grid's heap there (the same order: by distance, ties by index;
# results/perf/swarm-ab.txt).
_SMALL_TEAM = 64


@numba.njit(cache=True)
def _owners(p):
    """For every robot, the lowest index at exactly the same position (a stable sort by x, then
    by y within each run of equal x)."""
    n = p.shape[0]
    owner = np.arange(n)
    by_x = np.argsort(p[:, 0], kind="mergesort")
    a = 0
    while a < n:
        b = a + 1
        while b < n and p[by_x[b], 0] == p[by_x[a], 0]:
            b += 1
        if b - a > 1:
            run = by_x[a:b]
            run = run[np.argsort(p[run, 1], kind="mergesort")]
            for c in range(1, b - a):
                if p[run[c], 1] == p[run[c - 1], 1]:
                    owner[run[c]] = owner[run[c - 1]]
        a = b
    return owner


@numba.njit(cache=True)
def _grid(p):
    """Bucket the robots `p` (N, 2) of one configuration in a uniform grid over their bounding
    box, of square cells about the mean spacing: (x0, y0, side, columns, rows, starts, members);
    the robots of cell c = column · rows + row are ``members[starts[c]:starts[c + 1]]``, by
    increasing index. Its cells number at most 3N + 1."""
    n = p.shape[0]
    x_low = x_high = p[0, 0]
    y_low = y_high = p[0, 1]
    for j in range(1, n):
        x_low = min(x_low, p[j, 0])
        x_high = max(x_high, p[j, 0])
        y_low = min(y_low, p[j, 1])
        y_high = max(y_high, p[j, 1])
    width = x_high - x_low
    height = y_high - y_low
    side = max(np.sqrt(width * height / n), max(width, height) / n)
    if not side > 0.0:  # all robots at one position
        side = 1.0
    columns = int(width / side) + 1
    rows = int(height / side) + 1
    starts = np.zeros(columns * rows + 1, dtype=np.int64)
    cells = np.empty(n, dtype=np.int64)
    for j in range(n):
        cells[j] = _grid_column(p[j, 0], x_low, side, columns) * rows + _grid_column(p[j, 1], y_low, side, rows)
        starts[cells[j] + 1] += 1
    for c in range(columns * rows):
        starts[c + 1] += starts[c]
    members = np.empty(n, dtype=np.int64)
    filled = starts[:-1].copy()
    for j in range(n):
        members[filled[cells[j]]] = j
        filled[cells[j]] += 1
    return x_low, y_low, side, columns, rows, starts, members


@numba.njit(cache=True, inline="always")
def _grid_column(value, low, side, columns):
    """The grid column (or row) of a coordinate."""
    return min(int((value - low) / side), columns - 1)


@numba.njit(cache=True, inline="always")
def _heap_before(d, j, e, k):
    """Whether candidate (d, j) comes before (e, k): nearer, or as near with a lower index."""
    return d < e or (d == e and j < k)


@numba.njit(cache=True, inline="always")
def _heap_push(keys, values, size, d, j):
    """Add (d, j) to the binary min-heap keys[:size], values[:size]; returns the new size."""
    c = size
    while c > 0:
        parent = (c - 1) >> 1
        if not _heap_before(d, j, keys[parent], values[parent]):
            break
        keys[c] = keys[parent]
        values[c] = values[parent]
        c = parent
    keys[c] = d
    values[c] = j
    return size + 1


@numba.njit(cache=True, inline="always")
def _heap_pop(keys, values, size):
    """Remove the first candidate of the heap (its keys[0], values[0]); returns the new size."""
    size -= 1
    d = keys[size]
    j = values[size]
    c = 0
    while True:
        child = 2 * c + 1
        if child >= size:
            break
        if child + 1 < size and _heap_before(keys[child + 1], values[child + 1], keys[child], values[child]):
            child += 1
        if not _heap_before(keys[child], values[child], d, j):
            break
        keys[c] = keys[child]
        values[c] = values[child]
        c = child
    keys[c] = d
    values[c] = j
    return size


@numba.njit(cache=True)
def _gather_ring(grid, p, px, py, cx, cy, ring, keys, values, size):
    """Push the robots of the grid cells at Chebyshev distance `ring` from cell (cx, cy) onto the
    heap, keyed by squared distance to (px, py); returns the heap's size."""
    rows = grid[4]
    for gx in range(max(0, cx - ring), min(grid[3] - 1, cx + ring) + 1):
        if gx == cx - ring or gx == cx + ring:
            for gy in range(max(0, cy - ring), min(rows - 1, cy + ring) + 1):
                size = _push_cell(grid, p, px, py, gx * rows + gy, keys, values, size)
        else:
            if cy - ring >= 0:
                size = _push_cell(grid, p, px, py, gx * rows + cy - ring, keys, values, size)
            if cy + ring < rows:
                size = _push_cell(grid, p, px, py, gx * rows + cy + ring, keys, values, size)
    return size


@numba.njit(cache=True, inline="always")
def _push_cell(grid, p, px, py, c, keys, values, size):
    """Push the robots of grid cell c onto the heap; returns its size."""
    starts, members = grid[5], grid[6]
    for a in range(starts[c], starts[c + 1]):
        j = members[a]
        size = _heap_push(keys, values, size, (p[j, 0] - px) ** 2 + (p[j, 1] - py) ** 2, j)
    return size


@numba.njit(cache=True)
def _sort_all(p, px, py, keys, values):
    """All robots by squared distance to (px, py), ties by index, into keys and values (an
    insertion sort); returns their count."""
    n = p.shape[0]
    for a in range(n):
        d = (p[a, 0] - px) ** 2 + (p[a, 1] - py) ** 2
        b = a
        while b > 0 and keys[b - 1] > d:
            keys[b] = keys[b - 1]
            values[b] = values[b - 1]
            b -= 1
        keys[b] = d
        values[b] = a
    return n


@numba.njit(cache=True, inline="always")
def _ring_limit(ring, last_ring, side, slack):
    """The squared distance below which every candidate has been gathered once the rings up to
    `ring` are (robots of farther cells are more than ring · side away)."""
    if ring >= last_ring:
        return np.inf
    reach = ring * side - slack
    return reach * reach if reach > 0.0 else 0.0
