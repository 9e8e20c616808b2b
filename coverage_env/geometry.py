"""The geometry kernel: moments of Voronoi cells and Voronoi cells ∩ sensing disks, and the
Voronoi-neighbour (Delaunay) graph. Pure arrays in, pure arrays out; nothing here knows about
environments.

Algorithm (docs/design.md, "The kernel"):

1. For each robot i, clip a large box (the domain's bounds grown by 100 diameters) by the bisector
   half-planes {q : (p_j - p_i) · (q - (p_i + p_j) / 2) <= 0} of the other robots j, nearest
   first (ties by index), until the next robot is beyond twice the cell's reach (the distance
   from p_i to its farthest vertex): no farther bisector can cut it. The robots come from a
   uniform grid over the configuration (cells of about the mean spacing, built once per
   configuration), walked in rings around p_i and ordered by a heap, so a robot only looks at
   the robots near its cell (a team of at most `_SMALL_TEAM` robots sorts them all instead). The cell that remains is i's Voronoi cell; the robots j whose
   bisector contributes an edge of positive length are i's Voronoi neighbours, i.e. its
   Delaunay neighbours (up to that distance). Clipping the cell again by the domain's bounds
   gives its extent in x and the few bisectors that bound it inside the domain. Without the
   graph (``graph=False``) the box is the domain's bounds, so the clipping stops after the
   nearest few robots.
2. The cell (optionally ∩ the disk of radius r around p_i) is convex, so it meets each raster row
   (fixed x = x_k, the pixel row's centre) in one interval [a, b]: every active bisector bounds y
   from one side and the disk adds its chord. The integrals of φ, yφ and y²φ over [a, b] are two
   look-ups in the row prefix tables of `coverage_env.density.row_tables`, exact for the
   piecewise-constant φ; the x-moments take φ constant across the pixel row (the ∫(x - p_x)²
   term adds the row's own variance h²/12, which makes uniform densities exact).

A vertical bisector (robots at equal y) limits the cell's rows, and decides the row exactly at its
x by the lower-index tie rule. A row interval carrying less than 1e-12 of its row's mass is
dropped: its moments would be differences of prefix sums below their rounding, i.e. noise.

`lloyd_iterations` runs full-information Lloyd descent (p <- c(p), r = ∞) with the same two steps,
each configuration in one compiled loop, for the expert's restarts.

The sensor is a disk of radius r or (``square=True``, CoverageControl's window) the axis-aligned
square of half side r: either is convex, so the cell ∩ sensor still meets each row in one interval.

Explored maps (`explore`, `explored_moments`): a robot's explored set is a list of pixel runs per
row; the moments of its map (φ where explored, a constant u elsewhere) over a row interval are the
shared tables' integrals over the explored runs inside it plus u times the closed-form moments of
the rest, so no per-robot tables are built. `explored_moments` also builds CoverageControl's local
cell (the robots within a communication range, clipped to a window around the robot).

Cost per configuration: O(N log N) to bucket the robots, O(Σ_i candidates_i · log + degree_i²) for
the clipping (candidates_i: the robots within twice cell i's reach) plus O(Σ_i rows_i · degree_i)
for the integrals, independent of the raster's extent along y. Scratch memory is O(N) per thread.

Degenerate inputs are part of the contract. N = 1 gives one cell, the whole domain. Collinear
robots give strip cells. Coincident robots share a position: the lower index owns the cell and the
others get an empty one (mass 0, centroid = position); in the graph they are joined to each other
and to the same Voronoi neighbours. A robot with an empty cell has centroid equal to its position.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numba
import numpy as np
from numba.core import cgutils
from numba.extending import intrinsic

from coverage_env.density import TABLE_BLOCK, TABLE_BLOCK_SHIFT

# Per robot, the kernel writes these columns of its output row.
_MASS, _CX, _CY, _MASS_FULL, _CX_FULL, _CY_FULL, _COST = range(7)
_COLUMNS = 7
_BOX_TAG = -1
_MARGIN_DIAMETERS = 100.0
_EDGE_TOLERANCE = 1e-9
_ROW_SLACK = 1e-6
# A row interval holding less than this fraction of its row's mass is below the rounding of the
# prefix tables (its moments would be noise) and is dropped.
_NEGLIGIBLE = 1e-12
# Robot-rows (robots x the rows each one's computation spans: the raster's for the Voronoi
# moments, the window's for the explored maps) from which a kernel spreads the robots of a
# single configuration (the moments), of fewer than `_BATCH_THREADS` (the explored-map moments)
# or of any batch (the local maps) over numba's threads. Alternated on one machine,
# this made a CoverageControl-v0 step (32 robots, 1024 rows) faster
# (results/perf/spread-threads-ab.txt); the paper's world (10 robots, 80 rows) stays serial.
# Every robot is computed by one thread, in the serial order: the results do not depend on the
# thread count. Where other processes already hold every core, waking threads waits for time
# slices (many times the serial time, results/LOG.md): run such
# processes with NUMBA_NUM_THREADS=1 (or `numba.set_num_threads(1)`), which keeps every kernel
# serial.
_LARGE_CONFIGURATION = 2**13
# Batches of at least this many configurations spread the configurations over the threads.
_BATCH_THREADS = 4
# Teams up to this size take their candidates from one insertion sort of all robots, which costs
# less than the grid's heap there (the same order: by distance, ties by index;
# results/perf/swarm-ab.txt).
_SMALL_TEAM = 64
# Whether `_start_threads` has run.
_threads_started = False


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
    threads = _spread_threads(n_robots * tables.shape[2]) if batch == 1 else 1
    if threads > 1:
        _single_large(*arguments, threads)
    elif batch >= _BATCH_THREADS:
        _start_threads()
        _batch_parallel(*arguments)
    else:
        _batch_serial(*arguments)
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


def _spread_threads(robot_rows: int) -> int:
    """How many threads a kernel spreads robots over: numba's thread count once its `robot_rows`
    reach `_LARGE_CONFIGURATION`, else 1."""
    if robot_rows < _LARGE_CONFIGURATION:
        return 1
    _start_threads()
    return numba.get_num_threads()


def _start_threads() -> None:
    """Start numba's threads (done once per process, before the first parallel kernel) without
    changing torch's thread count.

    Numba's OpenMP threading layer starts by calling ``omp_set_num_threads(numba's thread count)``
    on the calling thread. torch's CPU build uses the same OpenMP runtime (libgomp) and, once it has
    run in that thread, reports and uses that setting as its own thread count, so a
    ``torch.set_num_threads(1)`` made before the first parallel kernel would silently become all
    cores. The count torch had is put back; numba keeps its own count (its parallel regions name
    their thread count).
    """
    global _threads_started
    if _threads_started:
        return
    torch = sys.modules.get("torch")
    torch_threads = torch.get_num_threads() if torch is not None else None
    numba.get_num_threads()  # starts the threading layer
    if torch is not None and torch.get_num_threads() != torch_threads:
        torch.set_num_threads(torch_threads)
    _threads_started = True


def _raster_slots(slots: np.ndarray | None, batch: int, rasters: int) -> np.ndarray:
    """`slots` as int64 indices of the raster each of `batch` configurations uses, checked; None:
    raster b for configuration b when there are `batch` rasters, raster 0 for all when one."""
    if slots is None:
        return np.zeros(batch, dtype=np.int64) if rasters == 1 else np.arange(batch, dtype=np.int64)
    slots = np.ascontiguousarray(slots, dtype=np.int64)
    if len(slots) != batch or (slots.size and (slots.min() < 0 or slots.max() >= rasters)):
        raise ValueError(f"slots must hold {batch} indices into {rasters} density rasters")
    return slots


def limit_range(adjacency: np.ndarray, positions: np.ndarray, radius: float, envs: np.ndarray) -> None:
    """Remove, in place, the edges of the graphs ``adjacency[b]`` (N, N), b in `envs`, between
    robots of ``positions[b]`` (N, 2) at distance ``||p_i - p_j|| >= radius``."""
    _limit_range(adjacency, np.ascontiguousarray(positions, dtype=np.float64), float(radius),
                 np.asarray(envs, dtype=np.int64))


@numba.njit(cache=True)
def _limit_range(adjacency, positions, radius, envs):
    for b in envs:
        for i in range(positions.shape[1]):
            for j in range(positions.shape[1]):
                if adjacency[b, i, j]:
                    dx = positions[b, i, 0] - positions[b, j, 0]
                    dy = positions[b, i, 1] - positions[b, j, 1]
                    adjacency[b, i, j] = np.sqrt(dx * dx + dy * dy) < radius


def neighbour_lists(adjacency: np.ndarray, positions: np.ndarray) -> tuple[list[int], np.ndarray, np.ndarray]:
    """One graph (N, N) in compressed rows: robot i's neighbours are ``targets[starts[i]:starts[i + 1]]``
    (increasing; `targets` (E,) int64), at displacements p_j - p_i in the same rows of
    `displacements` (E, 2)."""
    starts, targets, displacements = _neighbour_lists(np.ascontiguousarray(adjacency, dtype=np.bool_),
                                                      np.ascontiguousarray(positions, dtype=np.float64))
    return starts.tolist(), targets, displacements


@numba.njit(cache=True)
def _neighbour_lists(adjacency, positions):
    n = adjacency.shape[0]
    starts = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        starts[i + 1] = starts[i] + adjacency[i].sum()
    targets = np.empty(starts[n], dtype=np.int64)
    displacements = np.empty((starts[n], 2))
    e = 0
    for i in range(n):
        for j in range(n):
            if adjacency[i, j]:
                targets[e] = j
                displacements[e, 0] = positions[j, 0] - positions[i, 0]
                displacements[e, 1] = positions[j, 1] - positions[i, 1]
                e += 1
    return starts, targets, displacements


def edge_list(adjacency: np.ndarray, positions: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Directed edge index (2, E), both directions, and weights scale·||p_i - p_j|| (E,) of one graph."""
    sources, targets = np.nonzero(adjacency)
    weights = scale * np.linalg.norm(positions[sources] - positions[targets], axis=-1)
    return np.stack([sources, targets]).astype(np.int64), weights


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


@numba.njit(cache=True, inline="always")
def _edge(table, k, j):
    """The four values of pixel edge j of raster row k in blocked row tables (`density.row_tables`)."""
    return table[j >> TABLE_BLOCK_SHIFT, k, j & (TABLE_BLOCK - 1)]


@numba.njit(cache=True)
def _raster_shape(table):
    """(nx, ny) of the raster whose blocked row tables are `table` (its entries past edge ny are NaN)."""
    last = table.shape[0] - 1
    slot = 1
    while slot < TABLE_BLOCK and not np.isnan(table[last, 0, slot, 3]):
        slot += 1
    return table.shape[1], last * TABLE_BLOCK + slot - 1


@numba.njit(cache=True, inline="always")
def _row_integrals(table, k, y, y0, h, inv_h, last):
    """∫ from the row's start to y of φ, yφ, y²φ along raster row k (`last` = ny - 1)."""
    j = int((y - y0) * inv_h)
    if j < 0:
        j = 0
    elif j > last:
        j = last
    edge = y0 + j * h
    entry = _edge(table, k, j)
    value = entry[3]
    f0 = entry[0] + value * (y - edge)
    f1 = entry[1] + value * (y * y - edge * edge) * 0.5
    f2 = entry[2] + value * (y * y * y - edge * edge * edge) * (1.0 / 3.0)
    return f0, f1, f2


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


@numba.njit(cache=True)
def _raster_box(table, x0, y0, h):
    """(rows, (x0, y0, x1, y1)) of the raster whose row tables are `table`."""
    nx, ny = _raster_shape(table)
    return nx, (x0, y0, x0 + nx * h, y0 + ny * h)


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


@intrinsic
def _take(typingctx, counter):
    """counter[0] += 1 as one atomic operation; returns the value before."""

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        pointer = cgutils.get_item_pointer(context, builder, signature.args[0], array,
                                           [context.get_constant(numba.types.intp, 0)])
        return builder.atomic_rmw("add", pointer, context.get_constant(numba.types.int64, 1), "monotonic")

    return numba.types.int64(counter), codegen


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


# --------------------------------------------------------------------------- explored maps
#
# A robot's explored set is stored per raster row as a short sorted list of disjoint, non-adjacent
# pixel intervals [start, stop) (`explore` adds CoverageControl's sensor window, one interval per
# row it covers, merging on insert). Its explored map is φ on the set and a constant u elsewhere,
# so the moments of the map over a row interval [a, b] are the shared row tables' integrals of φ
# over the explored sub-intervals of [a, b] plus u times the closed-form moments of the rest:
# no per-robot tables, and a few bytes per explored run per row of state.

#: Columns of `explored_moments`' per-robot output: mass, x and y moments (per unit row width),
#: the mean of the cell polygon's vertices and how many there are.
_E_MASS, _E_X, _E_Y, _E_VX, _E_VY, _E_VERTICES = range(6)
#: Channels of `CoverageSim.map_observations`: explored map, neighbours' Δx and Δy, boundary,
#: explored share.
MAP_CHANNELS = 5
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
    threads = _spread_threads(batch * n * rows) if batch < _BATCH_THREADS else 1
    if threads > 1:
        _explored_spread(*arguments, threads)
    elif batch >= _BATCH_THREADS:
        _start_threads()
        _explored_batch(*arguments)
    else:
        _explored_serial(*arguments)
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
    threads = _spread_threads(batch * n * window)
    if threads > 1:
        _local_maps_spread(*arguments, threads)
    else:
        _local_maps(*arguments)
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
