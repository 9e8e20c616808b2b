"""Centralized (joint) Gymnasium views of the coverage task: one agent controls all N robots.

`CoverageGymEnv` is a `gymnasium.Env`; `CoverageVectorEnv` a native `gymnasium.vector.VectorEnv`
that steps B copies inside one `CoverageSim` (registered as the `vector_entry_point`, so
``gymnasium.make_vec("coverage_env/Coverage-v0", num_envs=B)`` uses it).

Observation (`obs_mode="paper"` only; "dict" is refused): `Box((N * 3,), float32)`, the robots'
features [p_i - c_i(r), m_i(r)] in robot order. Action: `Box((N * 2,), float32)` in
[-max_speed, max_speed], robot i's displacement at [2i, 2i + 2) (scaled down to `max_speed` in
norm, as in `CoverageEnv`). Reward: the team reward of
`reward_mode`. No termination; truncation after `max_cycles` steps. `info` holds
"coverage_reward" (J) and "peaks_covered".
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from coverage_env.config import CoverageConfig
from coverage_env.sim import CoverageSim


def _joint_spaces(sim: CoverageSim) -> tuple[spaces.Box, spaces.Box]:
    if sim.config.obs_mode != "paper":
        raise ValueError(
            f"CoverageConfig.obs_mode={sim.config.obs_mode!r}: the joint Gymnasium views support only 'paper' "
            "(use the PettingZoo CoverageEnv for 'dict' observations)"
        )
    n = sim.config.n_robots
    low, high = sim.feature_bounds()
    observation = spaces.Box(np.tile(low, n), np.tile(high, n), dtype=np.float32)
    speed = np.float32(sim.config.max_speed)
    action = spaces.Box(-speed, speed, shape=(2 * n,), dtype=np.float32)
    return observation, action


def _joint_actions(actions: Any, sim: CoverageSim) -> np.ndarray:
    """(B, N, 2) actions of every environment of `sim` from the flat joint actions (B, 2N)."""
    batch, n_robots = sim.n_envs, sim.config.n_robots
    try:
        array = np.asarray(actions)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numbers, got {type(actions).__name__}") from None
    if array.size != batch * n_robots * 2:
        raise ValueError(
            f"action must hold {2 * n_robots} numbers per environment ({batch} environment(s)), got shape {array.shape}"
        )
    return sim.validate_actions(array.reshape(batch, n_robots, 2))


class CoverageGymEnv(gymnasium.Env):
    """All N robots as one Gymnasium agent (see the module docstring for the spaces)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 8}

    def __init__(self, render_mode: str | None = None, config: CoverageConfig | None = None, **fields: Any) -> None:
        from coverage_env.env import CoverageEnv

        self._env = CoverageEnv(render_mode=render_mode, config=config, **fields)
        self.render_mode = render_mode
        self.config = self._env.config
        self.observation_space, self.action_space = _joint_spaces(self._env.sim)

    @property
    def sim(self) -> CoverageSim:
        """The underlying one-environment `CoverageSim`."""
        return self._env.sim

    @property
    def positions(self) -> np.ndarray:
        """(N, 2) robot positions (a copy)."""
        return self._env.positions

    def oracle(self):
        """Privileged episode information, as `CoverageEnv.oracle`."""
        return self._env.oracle()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(2**63 - 1))
        self._env.reset(seed=seed, options=options)
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        if not self._env.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        joint = _joint_actions(action, self.sim)[0]
        self._env.step(dict(zip(self._env.agents, joint)))
        return self._observation(), float(self.sim.rewards()[0]), False, bool(self.sim.truncated()[0]), self._info()

    def render(self):
        return self._env.render()

    def close(self) -> None:
        self._env.close()

    def _observation(self) -> np.ndarray:
        return self.sim.features()[0].ravel()

    def _info(self) -> dict:
        return {"coverage_reward": float(self.sim.reward[0]), "peaks_covered": float(self.sim.peaks_covered()[0])}


class CoverageVectorEnv(VectorEnv):
    """B joint coverage environments stepped together in one `CoverageSim`.

    Autoreset follows Gymnasium's default next-step mode: the step after an episode ends resets
    that environment and returns its first observation with reward 0.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, config: CoverageConfig | None = None, **fields: Any) -> None:
        fields.pop("render_mode", None)
        if config is None or fields:
            config = CoverageConfig.from_kwargs(**fields) if config is None else config.replace(**fields)
        self.sim = CoverageSim(config, n_envs=num_envs)
        self.config = self.sim.config
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _joint_spaces(self.sim)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._seed_source = np.random.default_rng()

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is None:
            seeds = None
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + b for b in range(self.num_envs)]
        else:
            seeds = list(seed)
        if seeds is not None:
            self._seed_source = np.random.default_rng(seeds[0])
        else:
            seeds = self._fresh_seeds(self.num_envs)
        positions = (options or {}).get("positions")
        self.sim.reset(seeds=seeds, positions=positions)
        self._needs_reset[:] = False
        return self._observations(), self._info()

    def step(self, actions: Any):
        joint = _joint_actions(actions, self.sim)
        joint[self._needs_reset] = 0.0
        rewards = self.sim.step(joint)
        truncated = self.sim.truncated()
        restarting = np.flatnonzero(self._needs_reset)
        if len(restarting):
            self.sim.reset(seeds=self._fresh_seeds(len(restarting)), env_indices=restarting)
            rewards[restarting] = 0.0
            truncated[restarting] = False
        self._needs_reset = truncated.copy()
        terminated = np.zeros(self.num_envs, dtype=bool)
        return self._observations(), rewards, terminated, truncated, self._info()

    def _fresh_seeds(self, count: int) -> list[int]:
        return [int(s) for s in self._seed_source.integers(2**63 - 1, size=count)]

    def _observations(self) -> np.ndarray:
        return self.sim.features().reshape(self.num_envs, -1)

    def _info(self) -> dict:
        return {"coverage_reward": self.sim.reward.copy(), "peaks_covered": self.sim.peaks_covered()}
