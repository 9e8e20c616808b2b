"""CoverageControl's three CVT baselines, batched, behind the `policies.base.Policy` protocol.

Each moves every robot toward a goal g_i at CoverageControl's speed law (``ComputeActions`` in
``algorithms/{decentralized,centralized,clairvoyant}_cvt.h``, v1.3.1): u_i = (g_i - p_i) scaled
down to `max_speed` (speed min(max_speed, ||g_i - p_i|| / Δt), Δt = 1 step), and nothing when
||g_i - p_i|| < kEps = 1e-10. They differ in the goal:

=====================  ============================================================  ==============
policy                 goal g_i                                                      reads
=====================  ============================================================  ==============
`DecentralizedCVT`     centroid of robot i's own explored map over its local         its features
                       Voronoi cell (robots within `comm_radius`, clipped to the
                       `local_map_size` window)
`CentralizedCVT`       centroid of the union of all robots' explored maps over its   the team's maps
                       whole Voronoi cell
`ClairvoyantCVT`       centroid of the true density over its whole Voronoi cell      `oracle`-level
=====================  ============================================================  ==============

A cell without mass has CoverageControl's fallback centroid, the mean of its polygon's vertices
(see `coverage_env.geometry.explored_moments`). The goals match CoverageControl's ``GetGoals()``
to a few hundredths of a pixel on its own worlds (docs/coveragecontrol.md, where the check is
described). Left out: CoverageControl's oscillation check (``CheckOscillation``: a robot whose
last positions repeat stops), which only stops a robot early.

`DecentralizedCVT` needs ``memory=True`` (its goal is the feature the sim computes then); the
other two read the sim through documented methods (`CoverageSim.union_map_moments`,
`CoverageSim.true_map_moments`), the centralized one also needs memory.

Position noise (``CoverageConfig.position_noise``): `DecentralizedCVT` acts on what each robot
knows, its features, built from the noisy estimates (`CoverageSim.estimates`), so it sees the
noise. `CentralizedCVT` and `ClairvoyantCVT` are references: they read the true positions (their
goals and their offsets g_i - p_i), so their episodes are those without noise, the bars a noisy
controller is compared with.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coverage_env.sim import CoverageSim
from policies.base import features_of

#: CoverageControl's kEps (``constants.h``): closer goals give no motion.
GOAL_EPS = 1e-10


def cvt_actions(offsets: np.ndarray, max_speed: float) -> np.ndarray:
    """CoverageControl's speed law from goal offsets g - p (..., 2): scaled down to `max_speed`,
    zero where the offset is below `GOAL_EPS` in norm; float32, as the action space."""
    offsets = np.asarray(offsets, dtype=np.float64)
    norms = np.linalg.norm(offsets, axis=-1, keepdims=True)
    scale = np.where(norms < GOAL_EPS, 0.0, np.minimum(1.0, max_speed / np.maximum(norms, GOAL_EPS)))
    return (offsets * scale).astype(np.float32)


def _sim_of(env: Any) -> CoverageSim:
    """The `CoverageSim` under a (possibly wrapped) `CoverageEnv`."""
    return env.unwrapped.sim if hasattr(env, "unwrapped") else env.sim


class _CVT:
    """Shared plumbing: the goal comes from `_goals(sim)` (B, N, 2)."""

    needs_memory = True

    def __init__(self) -> None:
        self.max_speed = np.inf
        self._env: Any = None

    def _check(self, sim: CoverageSim) -> None:
        if self.needs_memory and not sim.config.memory:
            raise ValueError(f"{type(self).__name__} needs explored maps: CoverageConfig.memory=True "
                             "(e.g. CoverageConfig.coveragecontrol())")

    def reset(self, env: Any) -> None:
        self.reset_batch(_sim_of(env))
        self._env = env

    def act(self, observations: dict[str, Any], infos: dict[str, dict]) -> dict[str, np.ndarray]:
        actions = self.act_batch(_sim_of(self._env))[0]
        return {agent: actions[int(agent.rsplit("_", 1)[1])] for agent in observations}

    def reset_batch(self, sim: CoverageSim) -> None:
        self._check(sim)
        self.max_speed = sim.config.max_speed

    def act_batch(self, sim: CoverageSim) -> np.ndarray:
        return cvt_actions(self._goals(sim) - sim.positions, self.max_speed)

    def _goals(self, sim: CoverageSim) -> np.ndarray:
        raise NotImplementedError


class DecentralizedCVT(_CVT):
    """Lloyd on each robot's own explored map over its comm-range local Voronoi cell
    (CoverageControl's DecentralizedCVT). Reads only each robot's observation: with memory the
    features [p - c, m] are exactly that cell's offset and mass, so u_i = -(p_i - c_i), limited."""

    def act(self, observations: dict[str, Any], infos: dict[str, dict]) -> dict[str, np.ndarray]:
        agents = list(observations)
        features = np.stack([features_of(observations[agent]) for agent in agents])
        return dict(zip(agents, cvt_actions(-features[..., :2].astype(np.float64), self.max_speed)))

    def act_batch(self, sim: CoverageSim) -> np.ndarray:
        return cvt_actions(-sim.features()[..., :2].astype(np.float64), self.max_speed)


class CentralizedCVT(_CVT):
    """Lloyd on the union of the team's explored maps over whole Voronoi cells (CoverageControl's
    CentralizedCVT, on its ``GetSystemExploredIDFMap``)."""

    def _goals(self, sim: CoverageSim) -> np.ndarray:
        return sim.union_map_moments()[1]


class ClairvoyantCVT(_CVT):
    """Lloyd on the true density over whole Voronoi cells (CoverageControl's ClairvoyantCVT, on
    its world map): privileged, the normalizer of the field's reported costs."""

    needs_memory = False

    def _goals(self, sim: CoverageSim) -> np.ndarray:
        return sim.true_map_moments()[1]
