"""One robot's Voronoi cell: the Sutherland-Hodgman clip by bisector half-planes (`_cell`,
with its workspace and the bounds it leaves: rows and bounding bisectors), the cell's interval
on a raster row, and the cell as a polygon (`_polygon`)."""

from __future__ import annotations

import numba
import numpy as np

from coverage_env.geometry.candidates import _SMALL_TEAM, _gather_ring, _grid_column, _heap_pop, _ring_limit, _sort_all

_BOX_TAG = -1
_MARGIN_DIAMETERS = 100.0
_EDGE_TOLERANCE = 1e-9
_ROW_SLACK = 1e-6


@numba.njit(cache=True, inline="always")
def _clip(xs, ys, tags, count, ax, ay, bound, tag, out_x, out_y, out_tags):
    """Sutherland-Hodgman: keep {ax·x + ay·y <= bound}. tags[k] labels the edge k -> k+1."""
    kept = 0
    for k in range(count):
        nxt = k + 1 if k + 1 < count else 0
        side_k = ax * xs[k] + ay * ys[k] - bound
        side_n = ax * xs[nxt] + ay * ys[nxt] - bound
        if side_k <= 0.0:
            out_x[kept] = xs[k]
            out_y[kept] = ys[k]
            out_tags[kept] = tags[k]
            kept += 1
            if side_n > 0.0:
                t = side_k / (side_k - side_n)
                out_x[kept] = xs[k] + t * (xs[nxt] - xs[k])
                out_y[kept] = ys[k] + t * (ys[nxt] - ys[k])
                out_tags[kept] = tag
                kept += 1
        elif side_n <= 0.0:
            t = side_k / (side_k - side_n)
            out_x[kept] = xs[k] + t * (xs[nxt] - xs[k])
            out_y[kept] = ys[k] + t * (ys[nxt] - ys[k])
            out_tags[kept] = tags[k]
            kept += 1
    return kept


@numba.njit(cache=True, inline="always")
def _cuts(xs, ys, count, ax, ay, bound):
    """Whether {ax·x + ay·y <= bound} cuts the polygon (finite coordinates), i.e. `_clip` would
    change it."""
    for k in range(count):
        if ax * xs[k] + ay * ys[k] - bound > 0.0:
            return True
    return False


@numba.njit(cache=True)
def _cell(i, p, grid, nx, box, h, graph, owner, work, bounds, adjacency, known=np.inf, mirror=False):
    """Clip robot i's cell: its Voronoi neighbours (row i of `adjacency`, with `graph`), the rows
    it may span and the bisectors bounding it inside `box` = (x0, y0, x1, y1), the bounds of the
    `nx` raster rows. The other robots come nearest-first (ties by index) from `grid` (`_grid` of
    `p`), only those at squared distance below `known`; the clipping stops at the first one
    beyond twice the cell's reach. `work` is its scratch (`_cell_workspace`); `bounds`
    (`_cell_bounds`, reset) receives the result: a bisector bounding y from below goes to the
    lower ones, one bounding it from above to the upper ones, each as its midpoint and dx/dy for
    (dx, dy) = p_j - p_i; a vertical one (dy = 0) narrows the rows instead. With `mirror` each
    neighbour's row gets i too (the graph's symmetrization, for a team without coincident robots)."""
    x0, y0, x1, y1 = box
    keys, values, ax_, ay_, at_, bx_, by_, bt_ = work
    rows, lower, upper, counts = bounds
    margin = _MARGIN_DIAMETERS * np.hypot(x1 - x0, y1 - y0) if graph else 0.0
    tolerance = _EDGE_TOLERANCE * (x1 - x0 + y1 - y0)
    px = p[i, 0]
    py = p[i, 1]
    grid_x, grid_y, side, columns, grid_rows = grid[0], grid[1], grid[2], grid[3], grid[4]
    cx = _grid_column(px, grid_x, side, columns)
    cy = _grid_column(py, grid_y, side, grid_rows)
    last_ring = max(cx, columns - 1 - cx, cy, grid_rows - 1 - cy)
    # Robots of cells beyond the gathered rings are at least ring · side away, less this for
    # rounding in their cell's index.
    slack = 1e-9 * (side * (columns + grid_rows) + abs(grid_x) + abs(grid_y))
    small = p.shape[0] <= _SMALL_TEAM
    head = 0  # the next candidate: keys[head], values[head]
    if small:
        size = _sort_all(p, px, py, keys, values)
        ring = last_ring
    else:
        ring = 0
        size = _gather_ring(grid, p, px, py, cx, cy, ring, keys, values, 0)
    limit = _ring_limit(ring, last_ring, side, slack)
    ax_[0] = x0 - margin
    ay_[0] = y0 - margin
    ax_[1] = x1 + margin
    ay_[1] = y0 - margin
    ax_[2] = x1 + margin
    ay_[2] = y1 + margin
    ax_[3] = x0 - margin
    ay_[3] = y1 + margin
    for k in range(4):
        at_[k] = _BOX_TAG
    count = 4
    reach = np.inf  # squared distance from p_i to the cell's farthest vertex
    while True:
        if size == 0 or not keys[head] < limit:
            # Every robot left is at least `limit` away: none left, none known, or the next stops
            # the clip.
            if ring >= last_ring or limit >= known or (limit > 0.0 and 0.25 * limit >= reach):
                break
            ring += 1
            size = _gather_ring(grid, p, px, py, cx, cy, ring, keys, values, size)
            limit = _ring_limit(ring, last_ring, side, slack)
            continue
        distance = keys[head]
        j = values[head]
        if small:
            head += 1
            size -= 1
        else:
            size = _heap_pop(keys, values, size)
        if not distance < known:
            break
        if j == i:
            continue
        if distance == 0.0:
            if graph:
                adjacency[i, j] = True
            continue
        if 0.25 * distance >= reach:
            break
        dx = p[j, 0] - px
        dy = p[j, 1] - py
        bound = dx * (px + 0.5 * dx) + dy * (py + 0.5 * dy)
        if not _cuts(ax_, ay_, count, dx, dy, bound):
            continue
        count = _clip(ax_, ay_, at_, count, dx, dy, bound, j, bx_, by_, bt_)
        ax_, bx_ = bx_, ax_
        ay_, by_ = by_, ay_
        at_, bt_ = bt_, at_
        reach = 0.0
        for k in range(count):
            reach = max(reach, (ax_[k] - px) ** 2 + (ay_[k] - py) ** 2)
    if graph:
        for k in range(count):
            tag = at_[k]
            if tag >= 0:
                nxt = k + 1 if k + 1 < count else 0
                if np.hypot(ax_[nxt] - ax_[k], ay_[nxt] - ay_[k]) > tolerance:
                    adjacency[i, tag] = True
                    if mirror:
                        adjacency[tag, i] = True
    if owner[i] != i:
        return  # a coincident robot with a lower index owns the cell
    count = _clip(ax_, ay_, at_, count, -1.0, 0.0, -x0, _BOX_TAG, bx_, by_, bt_)
    count = _clip(bx_, by_, bt_, count, 1.0, 0.0, x1, _BOX_TAG, ax_, ay_, at_)
    count = _clip(ax_, ay_, at_, count, 0.0, -1.0, -y0, _BOX_TAG, bx_, by_, bt_)
    count = _clip(bx_, by_, bt_, count, 0.0, 1.0, y1, _BOX_TAG, ax_, ay_, at_)
    if count == 0:
        return
    x_low = np.inf
    x_high = -np.inf
    bounding = 0  # the distinct robots whose bisectors bound the cell, listed in bt_
    for k in range(count):
        x_low = min(x_low, ax_[k])
        x_high = max(x_high, ax_[k])
        j = at_[k]
        if j < 0:
            continue
        j = owner[j]  # coincident robots give one bisector; ties are decided by its owner
        seen = False
        for a in range(bounding):
            seen = seen or bt_[a] == j
        if not seen:
            bt_[bounding] = j
            bounding += 1
    # Widened so that rounding never drops a row; the bisectors decide each row exactly.
    slack = _ROW_SLACK * h
    first = max(0, int(np.ceil((x_low - slack - x0) / h - 0.5)))
    last = min(nx - 1, int(np.floor((x_high + slack - x0) / h - 0.5)))
    for a in range(bounding):
        j = bt_[a]
        mid_x = 0.5 * (px + p[j, 0])
        mid_y = 0.5 * (py + p[j, 1])
        dx = p[j, 0] - px
        dy = p[j, 1] - py
        if dy == 0.0:
            # Rows beyond the vertical bisector, or on it when the lower index j owns it, are out.
            while first <= last and _beyond(dx * (x0 + (last + 0.5) * h - mid_x), j < i):
                last -= 1
            while first <= last and _beyond(dx * (x0 + (first + 0.5) * h - mid_x), j < i):
                first += 1
        else:
            side_ = 1 if dy > 0.0 else 0
            c = counts[side_]
            target = upper if dy > 0.0 else lower
            target[c, 0] = mid_x
            target[c, 1] = mid_y
            target[c, 2] = dx / dy
            counts[side_] = c + 1
    rows[0] = first
    rows[1] = last


@numba.njit(cache=True, inline="always")
def _beyond(side, tie_lost):
    """Whether a row lies beyond a vertical bisector: on its far side, or on it with the tie lost."""
    return side > 0.0 or (side == 0.0 and tie_lost)


@numba.njit(cache=True)
def _cell_bounds(n):
    """Where `_cell` puts one cell among n robots: its first and last row, its lower and upper
    bisectors (at most one per polygon vertex, n + 7) and how many of each (lower, upper)."""
    capacity = n + 12
    return (np.empty(2, dtype=np.int64), np.empty((capacity, 3)), np.empty((capacity, 3)),
            np.empty(2, dtype=np.int64))


@numba.njit(cache=True, inline="always")
def _reset_bounds(bounds):
    """No rows and no bisectors (the state `_cell` starts from)."""
    rows, _, _, counts = bounds
    rows[0] = 0
    rows[1] = -1
    counts[0] = 0
    counts[1] = 0


@numba.njit(cache=True)
def _cell_workspace(n):
    """The scratch of `_cell` for n robots: the candidates' heap (squared distances, indices) and
    the two polygons it clips between (x, y and edge tags each). A clip adds at most one vertex
    to the 4-vertex box: n - 1 bisectors and 4 domain sides leave at most n + 7."""
    capacity = n + 12
    return (np.empty(n), np.empty(n, dtype=np.int64),
            np.empty(capacity), np.empty(capacity), np.empty(capacity, dtype=np.int64),
            np.empty(capacity), np.empty(capacity), np.empty(capacity, dtype=np.int64))


@numba.njit(cache=True, inline="always")
def _row_interval(xc, y0, y1, bounds):
    """The interval [low, high] of a cell (`_cell_bounds`) on the row at x = xc (empty if low >= high)."""
    _, lower, upper, counts = bounds
    low = y0
    for a in range(counts[0]):
        low = max(low, lower[a, 1] - lower[a, 2] * (xc - lower[a, 0]))
    high = y1
    for a in range(counts[1]):
        high = min(high, upper[a, 1] - upper[a, 2] * (xc - upper[a, 0]))
    return low, high


@numba.njit(cache=True)
def _polygon(i, p, x0, y0, x1, y1, owner, known=np.inf):
    """Robot i's Voronoi cell among itself and the robots `p` at squared distance below `known`,
    clipped to the box [x0, x1] x [y0, y1], as a polygon (vertex count, xs, ys), clipped by the
    robots in index order; none for a robot that a coincident lower index owns."""
    n = p.shape[0]
    _, _, xs, ys, tags, xb, yb, tb = _cell_workspace(n)
    if owner[i] != i:
        return 0, xs, ys
    xs[0], ys[0], xs[1], ys[1], xs[2], ys[2], xs[3], ys[3] = x0, y0, x1, y0, x1, y1, x0, y1
    count = 4
    for j in range(n):
        if j == i or owner[j] != j:
            continue
        dx = p[j, 0] - p[i, 0]
        dy = p[j, 1] - p[i, 1]
        if dx == 0.0 and dy == 0.0 or not (p[j, 0] - p[i, 0]) ** 2 + (p[j, 1] - p[i, 1]) ** 2 < known:
            continue
        bound = dx * (p[i, 0] + 0.5 * dx) + dy * (p[i, 1] + 0.5 * dy)
        count = _clip(xs, ys, tags, count, dx, dy, bound, j, xb, yb, tb)
        xs, xb = xb, xs
        ys, yb = yb, ys
        tags, tb = tb, tags
        if count == 0:
            break
    return count, xs, ys
