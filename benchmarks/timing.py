"""`median_seconds`, the timing every performance figure uses. Standard library only, so that
`benchmarks/coveragecontrol/timing_inside_coveragecontrol.py` can import it in CoverageControl's
own environment."""

from __future__ import annotations

import statistics
import time
from typing import Callable


def median_seconds(task: Callable[[], object], repeats: int) -> float:
    """Median wall time of `task` over `repeats` runs, after one warm-up run."""
    task()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        task()
        times.append(time.perf_counter() - start)
    return statistics.median(times)
