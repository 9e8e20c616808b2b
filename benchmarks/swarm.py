"""`swarm_config`: a config's world scaled to another team size at constant density, for the
swarm-scale figures (`benchmarks.perf`) and the scale-up cases of the paper's experiments 3 and 4."""

from __future__ import annotations

import math

from coverage_env.config import CoverageConfig


def swarm_config(n_robots: int, base: CoverageConfig | None = None) -> CoverageConfig:
    """`base` (default the paper config) scaled to `n_robots` = k · its N at constant density: a
    world √k times as wide and as long with k times the peaks, the robots starting in a disk √k
    times as wide (the same density of robots, of peaks, and of robots at the start); everything
    else, the sensing radius and the peaks' widths included, unchanged. The sides are rounded to
    whole pixels where √k is not a whole number."""
    base = CoverageConfig() if base is None else base
    k = n_robots / base.n_robots
    scale = math.sqrt(k)
    h = base.resolution
    return base.replace(width=round(base.width * scale / h) * h, length=round(base.length * scale / h) * h,
                        n_robots=n_robots, n_peaks=max(1, round(base.n_peaks * k)), init_spread=base.init_spread * scale)
