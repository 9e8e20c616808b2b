"""coverage_env: multi-robot coverage control environments (PettingZoo and Gymnasium).

Importing the package registers ``coverage_env/Coverage-v0`` with both libraries:

>>> import coverage_env, pettingzoo, gymnasium
>>> env = pettingzoo.make("parallel", "coverage_env/Coverage-v0")   # CoverageEnv
>>> aec = pettingzoo.make("aec", "coverage_env/Coverage-v0")        # AEC form
>>> joint = gymnasium.make("coverage_env/Coverage-v0")              # one agent, all robots
>>> vec = gymnasium.make_vec("coverage_env/Coverage-v0", num_envs=8)  # native batched

``coverage_env.parallel_env(**fields)`` builds a `CoverageEnv` directly.

It also registers ``coverage_env/CoverageControl-v0``, the large-world task of CoverageControl
1.3.1 (1024 x 1024, 32 robots, square sensor, explored maps, communication range 128; see
`coverage_env.coveragecontrol`), with the same four entry points: its keyword arguments are
`CoverageConfig.coveragecontrol()`'s fields, and keywords given to ``make`` override them.

``coverage_env/CoverageRL-v0`` is the RL-ready task: the paper config with the reward PPO learns
from, delta J scaled (`RL_FIELDS`; the default task's per-step J, about -100 to -400, gives a critic
nothing to learn). Its episode return is ``reward_scale`` times J(p_T) - J(p_0), per robot.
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
COVERAGECONTROL_ID = "coverage_env/CoverageControl-v0"
RL_ID = "coverage_env/CoverageRL-v0"
#: The `CoverageConfig` fields of ``coverage_env/CoverageRL-v0``: every robot gets the team's
#: 0.1 (J(p_t) - J(p_{t-1})), rewards of order 0.1 per step.
RL_FIELDS = {"reward_mode": "delta", "reward_scale": 0.1}


def _register() -> None:
    from coverage_env.coveragecontrol import coveragecontrol_fields

    for env_id, kwargs in ((ENV_ID, None), (COVERAGECONTROL_ID, coveragecontrol_fields()), (RL_ID, RL_FIELDS)):
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="coverage_env.centralized:CoverageGymEnv",
                vector_entry_point="coverage_env.centralized:CoverageVectorEnv",
                kwargs=kwargs or {},
            )
        for kind, entry_point in (("parallel", "coverage_env.coverage_v0:parallel_env"),
                                  ("aec", "coverage_env.coverage_v0:env")):
            registry = pettingzoo.parallel_registry if kind == "parallel" else pettingzoo.aec_registry
            if env_id not in registry:
                # max_cycles goes to the spec's own field: pettingzoo.make(..., max_cycles=k) only
                # fills in a max_cycles that the spec's kwargs lack.
                fields = dict(kwargs or {})
                max_cycles = fields.pop("max_cycles", None)
                pettingzoo.register(kind, env_id, entry_point=entry_point, kwargs=fields, max_cycles=max_cycles)


_register()
