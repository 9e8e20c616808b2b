"""The one protocol every controller follows.

A policy is used in two ways, which give the same actions for the same state, bit for bit, and so
the same episode for the same seed, whatever the number of environments batched together and the
thread counts of torch and numba (`coverage_env.geometry` computes each robot on one thread, in
the serial order, also where it spreads one large configuration's robots over the threads):

* the plain PettingZoo loop::

      observations, infos = env.reset(seed=s)
      policy.reset(env)
      while env.agents:
          observations, rewards, terminations, truncations, infos = env.step(policy.act(observations, infos))

* the batched path over a `coverage_env.sim.CoverageSim` (data generation, evaluation)::

      sim.reset(seeds)
      policy.reset_batch(sim)
      while not sim.truncated().all():
          sim.step(policy.act_batch(sim))

Decentralized policies (Lloyd, GNN) read only observations, infos and the robots' own limits;
the clairvoyant expert reads the episode's density through the documented `oracle()` door.
With ``CoverageConfig.position_noise`` the observations (and the sim's `features`, `observed`,
`estimates`, `map_observations`, `area_offsets`) are built from noisy position estimates, so the
decentralized policies (Lloyd, DecentralizedCVT, GNN) act on them; the references (the
clairvoyant expert, ClairvoyantCVT, CentralizedCVT) read the true positions.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from coverage_env.sim import CoverageSim


@runtime_checkable
class Policy(Protocol):
    """A multi-robot controller usable in the PettingZoo loop and over a batched `CoverageSim`."""

    def reset(self, env: Any) -> None:
        """Prepare for a new episode of `env` (a `CoverageEnv`, just reset)."""

    def act(self, observations: dict[str, Any], infos: dict[str, dict]) -> dict[str, np.ndarray]:
        """Actions {agent: (2,) float32} for the live agents."""

    def reset_batch(self, sim: CoverageSim) -> None:
        """Prepare for new episodes in every environment of `sim` (just reset)."""

    def act_batch(self, sim: CoverageSim) -> np.ndarray:
        """(B, N, 2) actions for every robot of every environment of `sim`."""


def features_of(observation: Any) -> np.ndarray:
    """The [p - c, m] features of one agent's observation (either `obs_mode`)."""
    if isinstance(observation, dict):
        return np.asarray(observation["features"])
    return np.asarray(observation)


