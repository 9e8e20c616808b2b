"""coverage_env: multi-robot coverage control environments (PettingZoo and Gymnasium).

Importing the package registers ``coverage_env/Coverage-v0`` with both libraries:

>>> import coverage_env, pettingzoo, gymnasium
>>> env = pettingzoo.make("parallel", "coverage_env/Coverage-v0")   # CoverageEnv
>>> aec = pettingzoo.make("aec", "coverage_env/Coverage-v0")        # AEC form
>>> joint = gymnasium.make("coverage_env/Coverage-v0")              # one agent, all robots
>>> vec = gymnasium.make_vec("coverage_env/Coverage-v0", num_envs=8)  # native batched

``coverage_env.parallel_env(**fields)`` builds a `CoverageEnv` directly.
"""

from __future__ import annotations

import gymnasium
import pettingzoo

from coverage_env.config import CoverageConfig
from coverage_env.coverage_v0 import env, parallel_env, raw_env
from coverage_env.domain import Domain
from coverage_env.env import CoverageEnv, Oracle
from coverage_env.sim import CoverageSim

__version__ = "0.1.0"
__all__ = ["CoverageConfig", "CoverageEnv", "CoverageSim", "Domain", "Oracle", "env", "parallel_env", "raw_env"]

ENV_ID = "coverage_env/Coverage-v0"


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="coverage_env.centralized:CoverageGymEnv",
            vector_entry_point="coverage_env.centralized:CoverageVectorEnv",
        )
    for kind, entry_point in (("parallel", "coverage_env.coverage_v0:parallel_env"), ("aec", "coverage_env.coverage_v0:env")):
        registry = pettingzoo.parallel_registry if kind == "parallel" else pettingzoo.aec_registry
        if ENV_ID not in registry:
            pettingzoo.register(kind, ENV_ID, entry_point=entry_point)


_register()
