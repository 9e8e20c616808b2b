"""The batched episode loop that evaluation, data generation and the figures share.

`rollout(policy, config, seeds, record=...)` runs one episode per seed, `batch_size` environments
at a time over a `coverage_env.sim.CoverageSim` (the batched path of `policies.base`), and returns
the arrays named in `record`, each with the episodes along the first axis (E episodes of T steps,
N robots, K peaks, an nx x ny raster):

===============  ======================  =========================================================
name             shape                   what
===============  ======================  =========================================================
``reward``       (E, T + 1) f64          coverage reward J in the state at t = 0 .. T
``peaks``        (E, T + 1) f64          fraction of the peaks within sensing range (NaN for a
                                         user density raster)
``positions``    (E, T + 1, N, 2) f64    robot positions
``estimates``    (E, T + 1, N, 2) f64    the positions the robots observe with
                                         (`CoverageSim.estimates`: ``positions`` without noise)
``features``     (E, T + 1, N, 3) f32    node features [p - c(r), m(r)] (the observation)
``adjacency``    (E, T + 1, N, N) bool   Voronoi-neighbour graph (as observed, at the estimates)
``maps``         (E, T + 1, N, C, S, S)  the map observations (`CoverageSim.map_observations`,
                 f16                     needs ``memory``), in float16
``actions``      (E, T, N, 2) f32        the labeler's action in the state at t = 0 .. T - 1
``means``        (E, K, 2) f64           the episode's peak centres
``density``      (E, nx, ny) f64         the episode's density raster φ
===============  ======================  =========================================================

and always ``seeds`` (E,) int64. The state at t is the one after t steps (t = 0: just reset).
With ``every=k`` only the states t = 0, k, 2k, .. are recorded (and labelled): the second axis
then has len(range(0, T + 1, k)) entries (len(range(0, T, k)) for ``actions``).

The labeler is the hook of data generation: by default it is `policy` itself, so ``actions`` are
the actions the robots were driven with; a separate `labeler` (the expert) labels every state
that `policy` (the driver: a learner in DAgger) visits, without moving a robot. Each step asks
the labeler first, then the driver, then steps the sim.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
from tqdm.auto import tqdm

from coverage_env.config import CoverageConfig
from coverage_env.sim import CoverageSim

#: Read-outs recorded in every state t = 0 .. T: name -> (read-out of a sim, dtype).
STATES: dict[str, tuple[Callable[[CoverageSim], np.ndarray], type]] = {
    "reward": (lambda sim: sim.reward, np.float64),
    "peaks": (lambda sim: sim.peaks_covered(), np.float64),
    "positions": (lambda sim: sim.positions, np.float64),
    "estimates": (lambda sim: sim.estimates, np.float64),
    "features": (lambda sim: sim.features(), np.float32),
    "adjacency": (lambda sim: sim.observed.adjacency, np.bool_),
    "maps": (lambda sim: sim.map_observations(), np.float16),
}
#: Read-outs recorded once per episode, after its reset.
EPISODES: dict[str, tuple[Callable[[CoverageSim], np.ndarray], type]] = {
    "means": (lambda sim: sim.means, np.float64),
    "density": (lambda sim: sim.density, np.float64),
}
ACTIONS = "actions"


def rollout(
    policy: Any,
    config: CoverageConfig,
    seeds: Sequence[int],
    record: Sequence[str] = ("reward", "peaks"),
    batch_size: int | None = None,
    labeler: Any | None = None,
    progress: bool | str = False,
    every: int = 1,
) -> dict[str, np.ndarray]:
    """Run `policy` (batched protocol) for one episode per seed; the arrays of `record` (see the
    module docstring) and ``seeds``.

    Args:
        batch_size: environments per `CoverageSim` (default: all seeds in one).
        labeler: the policy whose actions ``actions`` records, reset and asked before `policy` in
            each batch and state (default: `policy`, asked once per state).
        progress: a progress bar over the steps, labelled with the string given or the policy's
            class name.
        every: record (and, with a separate `labeler`, label) every `every`-th state only.
    """
    known = (*STATES, *EPISODES, ACTIONS)
    unknown = [name for name in record if name not in known]
    if unknown:
        raise ValueError(f"rollout cannot record {unknown}; it records {list(known)}")
    seeds = np.asarray(list(seeds), dtype=np.int64)
    if len(seeds) == 0 or (batch_size is not None and batch_size < 1) or every < 1:
        raise ValueError(f"rollout needs seeds, a batch_size >= 1 and every >= 1; got {len(seeds)} seeds, "
                         f"batch_size={batch_size}, every={every}")
    states = [name for name in record if name in STATES]
    episodes = [name for name in record if name in EPISODES]
    labeler = None if labeler is policy else labeler
    steps, count = config.max_cycles, len(seeds)
    batch_size = batch_size or count
    arrays: dict[str, np.ndarray] = {}
    label = progress if isinstance(progress, str) else type(policy).__name__
    bar = tqdm(total=count * steps, desc=label, unit="step", disable=not progress, leave=False)
    for start in range(0, count, batch_size):
        chunk = seeds[start : start + batch_size]
        rows = slice(start, start + len(chunk))
        sim = CoverageSim(config, n_envs=len(chunk))
        sim.reset(seeds=chunk.tolist())
        if labeler is not None:
            labeler.reset_batch(sim)
        policy.reset_batch(sim)
        arrays = arrays or _allocate(sim, record, count, every)
        for name in episodes:
            arrays[name][rows] = EPISODES[name][0](sim)
        _read_states(sim, states, arrays, rows, 0)
        for t in range(steps):
            recorded = t % every == 0
            labels = None if labeler is None or not recorded else labeler.act_batch(sim)
            actions = policy.act_batch(sim)
            if ACTIONS in arrays and recorded:
                arrays[ACTIONS][rows, t // every] = actions if labels is None else labels
            sim.step(actions)
            if (t + 1) % every == 0:
                _read_states(sim, states, arrays, rows, (t + 1) // every)
            bar.update(len(chunk))
    bar.close()
    return {**arrays, "seeds": seeds}


def _read_states(sim: CoverageSim, names: list[str], arrays: dict[str, np.ndarray], rows: slice, t: int) -> None:
    for name in names:
        arrays[name][rows, t] = STATES[name][0](sim)


def _allocate(sim: CoverageSim, record: Sequence[str], count: int, every: int) -> dict[str, np.ndarray]:
    """Empty arrays for `count` episodes of `record` (every `every`-th state), shaped after the
    read-outs of `sim` (just reset)."""
    steps, arrays = sim.config.max_cycles, {}
    for name in record:
        if name in STATES:
            read, dtype = STATES[name]
            arrays[name] = np.empty((count, len(range(0, steps + 1, every))) + np.shape(read(sim))[1:], dtype)
        elif name in EPISODES:
            read, dtype = EPISODES[name]
            arrays[name] = np.empty((count,) + np.shape(read(sim))[1:], dtype)
        else:
            arrays[name] = np.empty((count, len(range(0, steps, every)), sim.config.n_robots, 2), np.float32)
    return arrays
