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

Modules: `voronoi` (`cell_moments`, `lloyd_iterations`), `graph` (helpers on its graphs),
`explored` (explored maps and their moments), `local_maps` (LPAC's perception input); the shared
pieces: `cells` (clipping one cell, its row intervals and polygon), `candidates` (the other robots,
nearest first), `raster` (reading the row tables) and `dispatch` (rasters, threads).
"""

from coverage_env.geometry import dispatch
from coverage_env.geometry.explored import (ZERO_MASS_FRACTION, explore, explored_mask, explored_moments,
                                            grow_intervals, window_bounds)
from coverage_env.geometry.graph import edge_list, limit_range, neighbour_lists
from coverage_env.geometry.local_maps import MAP_CHANNELS, local_maps
from coverage_env.geometry.voronoi import CellMoments, cell_moments, cell_polygons, lloyd_iterations

__all__ = [
    "MAP_CHANNELS",
    "ZERO_MASS_FRACTION",
    "CellMoments",
    "cell_moments",
    "cell_polygons",
    "edge_list",
    "explore",
    "explored_mask",
    "explored_moments",
    "grow_intervals",
    "limit_range",
    "local_maps",
    "lloyd_iterations",
    "neighbour_lists",
    "window_bounds",
]

# The threshold under the name docs/performance.md gives it.
_LARGE_CONFIGURATION = dispatch._LARGE_CONFIGURATION
