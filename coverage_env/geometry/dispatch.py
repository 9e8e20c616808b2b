"""How the kernels are dispatched: which raster each configuration uses, when a kernel spreads
over numba's threads, starting those threads, and the atomic counter that hands out
configurations to them."""

from __future__ import annotations

import sys

import numba
import numpy as np
from numba.core import cgutils
from numba.extending import intrinsic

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
# Whether `_start_threads` has run.
_threads_started = False


def _run_kernel(serial, spread, batched, arguments: tuple, batch: int, robot_rows: int | None) -> None:
    """Run one of a kernel's three forms on `arguments`: `spread` (the robots over numba's
    threads, their count appended to the arguments) where `robot_rows` reaches
    `_LARGE_CONFIGURATION`, else `batched` (the configurations over the threads) for a `batch` of
    at least `_BATCH_THREADS`, else `serial`. `robot_rows` None: this call does not spread;
    `batched` None: the kernel never batches."""
    threads = 1 if robot_rows is None else _spread_threads(robot_rows)
    if threads > 1:
        spread(*arguments, threads)
    elif batched is not None and batch >= _BATCH_THREADS:
        _start_threads()
        batched(*arguments)
    else:
        serial(*arguments)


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


@intrinsic
def _take(typingctx, counter):
    """counter[0] += 1 as one atomic operation; returns the value before."""

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        pointer = cgutils.get_item_pointer(context, builder, signature.args[0], array,
                                           [context.get_constant(numba.types.intp, 0)])
        return builder.atomic_rmw("add", pointer, context.get_constant(numba.types.int64, 1), "monotonic")

    return numba.types.int64(counter), codegen
