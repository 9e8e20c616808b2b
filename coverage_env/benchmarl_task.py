"""BenchMARL tasks of the coverage environments: `CoverageTask`, the native `CoverageTorchRLEnv`.

Needs the ``[benchmarl]`` extra (BenchMARL 1.5.2 with torchrl 0.11, in a venv of its own: see
docs/marl.md), imported when this module is imported::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from coverage_env.benchmarl_task import CoverageTask

    experiment = Experiment(task=CoverageTask.COVERAGE_RL.get_from_yaml(), algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                            seed=0, config=ExperimentConfig.get_from_yaml())
    experiment.run()

=================  =========================================================================
task               its default config
=================  =========================================================================
``COVERAGE``       ``coverage_env/Coverage-v0``: the paper config, per-step J as the reward
``COVERAGE_RL``    ``coverage_env/CoverageRL-v0``: the same with scaled delta J (`RL_FIELDS`)
=================  =========================================================================

A task's config is a dict of `CoverageConfig` fields and `CoverageTorchRLEnv`'s own keywords
(``area_offsets``, ``robot_rewards``, ``group``); ``get_task(config)`` replaces the default, and
``get_from_yaml(path)`` reads one from a YAML file (BenchMARL's own tasks read theirs from its
package). The env's "state" is the task's state, which BenchMARL's MAPPO critic takes.
"""

from __future__ import annotations

import importlib.util
from typing import Any, Callable

from coverage_env import RL_FIELDS
from coverage_env.extras import require

require("benchmarl")
from benchmarl.environments.common import Task, TaskClass  # noqa: E402
from benchmarl.utils import _read_yaml_config  # noqa: E402
from torchrl.data import Composite  # noqa: E402

from coverage_env.torchrl_env import CoverageTorchRLEnv  # noqa: E402

__all__ = ["CoverageTask", "CoverageTaskClass"]

#: Each task's default config.
DEFAULT_CONFIGS = {"COVERAGE": {}, "COVERAGE_RL": dict(RL_FIELDS)}


class CoverageTaskClass(TaskClass):
    """A coverage task: `CoverageTorchRLEnv` with the task's config (see the module doc)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], CoverageTorchRLEnv]:
        if not continuous_actions:
            raise ValueError(f"{self.name}: the coverage tasks have continuous actions only")
        config = dict(self.config)
        CoverageTorchRLEnv(num_envs=1, **config)  # refuse a bad config here, before BenchMARL builds anything

        def make() -> CoverageTorchRLEnv:
            env = CoverageTorchRLEnv(num_envs=num_envs, device=device, **config)
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: CoverageTorchRLEnv) -> bool:
        return importlib.util.find_spec("pygame") is not None

    def max_steps(self, env: CoverageTorchRLEnv) -> int:
        return env.config.max_cycles

    def group_map(self, env: CoverageTorchRLEnv) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: CoverageTorchRLEnv) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite({env.group: spec[env.group].clone()})

    def state_spec(self, env: CoverageTorchRLEnv) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def info_spec(self, env: CoverageTorchRLEnv) -> None:
        return None

    def action_spec(self, env: CoverageTorchRLEnv) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: CoverageTorchRLEnv) -> None:
        return None

    @staticmethod
    def env_name() -> str:
        return "coverage_env"


class CoverageTask(Task):
    """The coverage tasks (BenchMARL's enum of an environment's tasks)."""

    COVERAGE = None
    COVERAGE_RL = None

    @staticmethod
    def associated_class() -> type[CoverageTaskClass]:
        return CoverageTaskClass

    def get_from_yaml(self, path: str | None = None) -> CoverageTaskClass:
        """The task with its default config (`DEFAULT_CONFIGS`), or with the config in the YAML file `path`."""
        config = dict(DEFAULT_CONFIGS[self.name]) if path is None else _read_yaml_config(path)
        return self.get_task(config=config)
