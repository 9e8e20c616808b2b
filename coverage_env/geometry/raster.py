"""Reading the blocked row tables of a density raster (`coverage_env.density.row_tables`): one
pixel edge, the raster's shape and box, and the integrals of φ, yφ, y²φ along a row."""

from __future__ import annotations

import numba
import numpy as np

from coverage_env.density import TABLE_BLOCK, TABLE_BLOCK_SHIFT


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
def _raster_box(table, x0, y0, h):
    """(rows, (x0, y0, x1, y1)) of the raster whose row tables are `table`."""
    nx, ny = _raster_shape(table)
    return nx, (x0, y0, x0 + nx * h, y0 + ny * h)
