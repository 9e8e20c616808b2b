"""The clairvoyant expert of Gosrich et al.: plan a good configuration with full information, then
drive there.

Planning (`plan`): M random starts uniform in the domain, each improved by full-information
Lloyd iterations p <- c(p) (r = ∞) until max_i ||p_i - c_i||_∞ < `tolerance` or `max_iterations`; the
configuration with the best coverage reward J is kept (ranked by J itself). Acting: robots are
assigned to the planned goals by the Hungarian algorithm on squared distance from their *current*
positions, recomputed at every call, and driven with speed-limited proportional control. Because
the assignment is recomputed, the expert labels any state, not just its own trajectory (DAgger).

The M runs (and, over a `CoverageSim`, the runs of every environment) are one call of
`coverage_env.geometry.lloyd_iterations`, each run its own compiled loop. The random starts are drawn from a generator seeded by (`seed`, a checksum of the
episode's density), so the plan depends only on the episode, not on the order episodes come in.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from coverage_env.geometry import cell_moments, lloyd_iterations
from coverage_env.oracle import Oracle
from coverage_env.sim import CoverageSim, limit_speed

#: M, the expert's random starts unless told otherwise (`ExpertPolicy`'s default; the paper's 16).
N_RUNS = 16


@dataclass(frozen=True)
class ExpertPlan:
    """Result of planning one episode.

    Attributes:
        goals: (N, 2) the best configuration found.
        run_rewards: (M,) J of every run's final configuration.
        run_configurations: (M, N, 2) every run's final configuration.
        best_run: index of the run whose configuration became `goals`.
        iterations: Lloyd iterations performed (the batch stops when all runs converged).
    """

    goals: np.ndarray
    run_rewards: np.ndarray
    run_configurations: np.ndarray
    best_run: int
    iterations: int


class ExpertPolicy:
    """Clairvoyant controller: best of `n_runs` full-information Lloyd runs, Hungarian assignment,
    u = clip(gain · (goal - p), max_speed)."""

    def __init__(
        self,
        n_runs: int = N_RUNS,
        max_iterations: int = 100,
        tolerance: float = 1e-3,
        gain: float = 1.0,
        seed: int = 0,
    ) -> None:
        if n_runs < 1 or max_iterations < 0 or not gain > 0 or not tolerance >= 0:
            raise ValueError(
                f"ExpertPolicy needs n_runs >= 1, max_iterations >= 0, gain > 0, tolerance >= 0; got "
                f"n_runs={n_runs}, max_iterations={max_iterations}, gain={gain}, tolerance={tolerance}"
            )
        self.n_runs = n_runs
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.gain = gain
        self.seed = seed
        self.max_speed = np.inf
        self.plans: list[ExpertPlan] = []
        self._env: Any = None
        self._index: dict[str, int] = {}

    # ----------------------------------------------------------- planning
    def plan(self, oracle: Oracle, n_robots: int) -> ExpertPlan:
        """Plan one episode from its oracle."""
        return self._plan_many([oracle], n_robots)[0]

    def _plan_many(self, oracles: list[Oracle], n_robots: int) -> list[ExpertPlan]:
        m = self.n_runs
        domain = oracles[0].domain
        starts = np.concatenate([self._random_starts(oracle, n_robots) for oracle in oracles])
        tables = oracles[0].tables[None] if len(oracles) == 1 else np.stack([oracle.tables for oracle in oracles])
        slots = np.repeat(np.arange(len(oracles)), m)
        configurations, per_configuration = lloyd_iterations(
            starts, tables, domain.origin, domain.resolution, self.max_iterations, self.tolerance, slots
        )
        iterations = int(per_configuration.max()) if len(per_configuration) else 0
        rewards = cell_moments(configurations, tables, domain.origin, domain.resolution, np.inf, slots,
                               graph=False).reward
        plans = []
        for e in range(len(oracles)):
            runs = slice(e * m, (e + 1) * m)
            best = int(np.argmax(rewards[runs]))
            plans.append(
                ExpertPlan(configurations[runs][best].copy(), rewards[runs].copy(), configurations[runs].copy(), best, iterations)
            )
        return plans

    def _random_starts(self, oracle: Oracle, n_robots: int) -> np.ndarray:
        checksum = zlib.crc32(np.ascontiguousarray(oracle.density).data)
        rng = np.random.default_rng([self.seed, checksum])
        return oracle.domain.sample(rng, self.n_runs * n_robots).reshape(self.n_runs, n_robots, 2)

    # ------------------------------------------------------------- acting
    def reset(self, env: Any) -> None:
        """Plan the episode of `env` (through `env.oracle()`); `act` then reads `env.positions`."""
        self._env = env
        self._index = {agent: i for i, agent in enumerate(env.possible_agents)}
        self.max_speed = env.config.max_speed
        self.plans = [self.plan(env.oracle(), env.config.n_robots)]

    def act(self, observations: dict[str, Any], infos: dict[str, dict]) -> dict[str, np.ndarray]:
        actions = self.controls(self._env.positions, self.plans[0].goals)
        return {agent: actions[self._index[agent]] for agent in observations}

    def reset_batch(self, sim: CoverageSim) -> None:
        self.max_speed = sim.config.max_speed
        self.plans = self._plan_many([sim.oracle(b) for b in range(sim.n_envs)], sim.config.n_robots)

    def act_batch(self, sim: CoverageSim) -> np.ndarray:
        return np.stack([self.controls(sim.positions[b], self.plans[b].goals) for b in range(sim.n_envs)])

    def controls(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """(N, 2) speed-limited P-control toward the Hungarian assignment of `goals`."""
        gaps = positions[:, None, :] - goals[None, :, :]
        robots, targets = linear_sum_assignment(np.einsum("ijk,ijk->ij", gaps, gaps))
        assigned = np.empty_like(positions)
        assigned[robots] = goals[targets]
        return limit_speed(self.gain * (assigned - positions), self.max_speed, np.float32)
