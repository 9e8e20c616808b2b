"""`CoverageSB3VecEnv`: the native Gymnasium vector env as a Stable-Baselines3 `VecEnv`.

SB3 takes only its own `VecEnv`, not a `gymnasium.vector.VectorEnv`. This adapter steps the B
joint environments of a `coverage_env.centralized.CoverageVectorEnv` in ``SAME_STEP`` autoreset
mode, in one `CoverageSim` step, and returns what SB3's `DummyVecEnv` of B `CoverageGymEnv` s
returns: float32 rewards, dones, and per environment the step's info with
"TimeLimit.truncated" and, where an episode ended, "terminal_observation" (the reset's info goes
to `reset_infos`). Needs the ``[sb3]`` extra (imported when this module is imported)::

    from coverage_env.wrappers import CoverageSB3VecEnv
    venv = CoverageSB3VecEnv(gymnasium.make_vec("coverage_env/Coverage-v0", num_envs=16, autoreset_mode="SameStep"))
    model = stable_baselines3.PPO("MlpPolicy", venv).learn(100_000)

`seed(s)` makes the next `reset` start environment b's episode of seed s + b (as SB3's vec envs);
`set_options` takes nothing but ``{"positions": (N, 2)}`` per environment. The environments live
in one sim: `get_attr` / `set_attr` read and write the vector env's attributes (the same for
every index), `env_method` is refused, and nothing renders.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode

from coverage_env.centralized import CoverageVectorEnv
from coverage_env.extras import require

require("stable_baselines3")
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices  # noqa: E402

__all__ = ["CoverageSB3VecEnv"]


class CoverageSB3VecEnv(VecEnv):
    """SB3 `VecEnv` over `env`, a `CoverageVectorEnv` with ``autoreset_mode=SAME_STEP``."""

    def __init__(self, env: CoverageVectorEnv) -> None:
        if not isinstance(env, CoverageVectorEnv):
            raise TypeError(f"CoverageSB3VecEnv wraps a CoverageVectorEnv, got {type(env).__name__}")
        if env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"CoverageSB3VecEnv needs autoreset_mode=SAME_STEP (SB3's), got {env.autoreset_mode}: "
                             'make the env with gymnasium.make_vec(..., autoreset_mode="SameStep")')
        self.env = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        seeds = None if all(seed is None for seed in self._seeds) else list(self._seeds)
        options = None
        if any(self._options):
            if any(set(options) != {"positions"} for options in self._options):
                raise ValueError(f"CoverageSB3VecEnv options must be {{'positions': (N, 2)}} for every environment, "
                                 f"got {self._options}")
            options = {"positions": np.stack([options["positions"] for options in self._options])}
        obs, info = self.env.reset(seed=seeds, options=options)
        self.reset_infos = self._info_list(info)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        finished = np.flatnonzero(dones)
        step_info = info
        if len(finished):
            final = info["final_info"]
            step_info = {key: np.where(dones, final[key], info[key]) for key in ("coverage_reward", "peaks_covered")}
            fresh = self._info_list(info)
            for b in finished:
                self.reset_infos[b] = fresh[b]
        infos = self._info_list(step_info, truncated & ~terminated)
        for b in finished:
            infos[b]["terminal_observation"] = info["final_obs"][b]
        return obs, rewards.astype(np.float32), dones, infos

    def _info_list(self, info: dict, time_limit: np.ndarray | None = None) -> list[dict[str, Any]]:
        """One dict per environment of the batched "coverage_reward" and "peaks_covered" (and
        "TimeLimit.truncated" from `time_limit`)."""
        infos = [{"coverage_reward": j, "peaks_covered": p}
                 for j, p in zip(info["coverage_reward"].tolist(), info["peaks_covered"].tolist())]
        if time_limit is not None:
            for entry, limit in zip(infos, time_limit.tolist()):
                entry["TimeLimit.truncated"] = limit
        return infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if len(list(self._get_indices(indices))) != self.num_envs:
            raise ValueError(f"set_attr({attr_name!r}): the environments share one vector env; set it for all of them")
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        raise NotImplementedError(f"env_method({method_name!r}): the environments share one CoverageVectorEnv, "
                                  "which has no per-environment methods; call it on .env")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
