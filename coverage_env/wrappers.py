"""Wrappers for libraries with stricter expectations than the PettingZoo and Gymnasium APIs.

`CoverageSB3VecEnv` (from `coverage_env.sb3`, needs the ``[sb3]`` extra) makes the native
Gymnasium vector env a Stable-Baselines3 `VecEnv`.

`FixedShapeInfos` turns each agent's info dict into fixed-shape numeric arrays, which TorchRL's
`PettingZooWrapper` needs (it stacks every info value into one tensor per agent group)::

    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    env = PettingZooWrapper(env=FixedShapeInfos(coverage_env.parallel_env()), use_mask=False)
"""

from __future__ import annotations

import numpy as np
from pettingzoo.utils import BaseParallelWrapper


class FixedShapeInfos(BaseParallelWrapper):
    """Replaces `CoverageEnv`'s infos by fixed-shape arrays, the same for every agent and step.

    Per agent: "mass" (float64 scalar), "centroid" (2,), "neighbour_mask" (N,) int8 with 1 for
    Voronoi neighbours, and "displacements" (N, 2) with p_j - p_i in row j for neighbours and 0
    elsewhere (robot index j = position in `possible_agents`).
    """

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations, self._fixed(infos)

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, self._fixed(infos)

    def state(self):
        return self.env.state()

    def _fixed(self, infos: dict) -> dict:
        index = {agent: i for i, agent in enumerate(self.possible_agents)}
        n = len(self.possible_agents)
        fixed = {}
        for agent, info in infos.items():
            mask = np.zeros(n, dtype=np.int8)
            displacements = np.zeros((n, 2))
            rows = [index[name] for name in info["neighbours"]]
            mask[rows] = 1
            displacements[rows] = info["displacements"]
            fixed[agent] = {
                "mass": np.float64(info["mass"]),
                "centroid": np.asarray(info["centroid"], dtype=np.float64),
                "neighbour_mask": mask,
                "displacements": displacements,
            }
        return fixed


def __getattr__(name: str):
    # The SB3 adapter needs the [sb3] extra: imported only when asked for.
    if name == "CoverageSB3VecEnv":
        from coverage_env.sb3 import CoverageSB3VecEnv

        return CoverageSB3VecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
