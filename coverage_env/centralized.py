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

import warnings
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

    ``autoreset_mode`` (an `AutoresetMode` or its value, kept in ``metadata["autoreset_mode"]``
    and as an attribute, as `gymnasium.vector.SyncVectorEnv` has them) says what happens when an
    episode ends (Gymnasium's three modes, https://farama.org/Vector-Autoreset-Mode):

    * ``NEXT_STEP`` (default): the step after it resets that environment and returns its first
      observation with reward 0, not done (that step's action for it is ignored);
    * ``SAME_STEP``: the step that ends it resets the environment at once and returns the new
      episode's first observation; the last observation and info of the finished episode are in
      ``infos["final_obs"]`` (an object array, None for the others) and ``infos["final_info"]``,
      with the masks ``"_final_obs"`` / ``"_final_info"`` (what TorchRL's `GymWrapper` and the SB3
      adapter `coverage_env.wrappers.CoverageSB3VecEnv` read);
    * ``DISABLED``: no autoreset; ``reset(options={"reset_mask": mask})`` with `mask` a (B,) bool
      array resets those environments only (the others keep their episodes), and stepping an
      environment whose episode ended is an error (TorchRL's preferred mode).

    ``reset(seed=s)`` starts environment b's episode of seed s + b (a list: one seed per
    environment, those of the masked ones used); later episodes draw their seeds from a generator
    seeded with the first. ``options["positions"]``: start positions of the reset environments,
    (K, N, 2). Infos hold "coverage_reward" and "peaks_covered" (B,) with their ``"_"`` masks.
    Nothing renders: a `render_mode` is refused (render `CoverageGymEnv` or `CoverageEnv`).
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, config: CoverageConfig | None = None, *,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, render_mode: str | None = None,
                 **fields: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: CoverageVectorEnv does not render (render_modes []); "
                             "render one env: gymnasium.make(..., render_mode=...) or coverage_env.parallel_env(...)")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode={autoreset_mode!r}: must be one of "
                             f"{[mode.value for mode in AutoresetMode]} or an AutoresetMode") from None
        if config is None or fields:
            config = CoverageConfig.from_kwargs(**fields) if config is None else config.replace(**fields)
        self.sim = CoverageSim(config, n_envs=num_envs)
        self.config = self.sim.config
        self.num_envs = num_envs
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.single_observation_space, self.single_action_space = _joint_spaces(self.sim)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._seed_source = np.random.default_rng()

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        positions = options.pop("positions", None)
        if options:
            warnings.warn(f"CoverageVectorEnv.reset ignores unknown option(s) {sorted(options)}; "
                          "known: ['positions', 'reset_mask']")
        if seed is None:
            seeds = None
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            seeds = self.sim.validate_seeds([int(seed) + b for b in range(self.num_envs)], self.num_envs)
        else:
            seeds = self.sim.validate_seeds(seed, self.num_envs)
        indices = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if positions is not None:
            self.sim.validate_positions(positions, len(indices))  # before a seed is drawn
        if seeds is not None and mask is None:
            self._seed_source = np.random.default_rng(seeds[0])
        chosen = self._fresh_seeds(len(indices)) if seeds is None else [seeds[b] for b in indices]
        self.sim.reset(seeds=chosen, positions=positions, env_indices=None if mask is None else indices)
        self._needs_reset[indices] = False
        return self._observations(), self._info()

    def _reset_mask(self, mask: Any) -> np.ndarray | None:
        """`options["reset_mask"]` checked as Gymnasium's vector envs check it (None: every env)."""
        if mask is None:
            return None
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            got = f"ndarray {mask.dtype} {mask.shape}" if isinstance(mask, np.ndarray) else type(mask).__name__
            raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({self.num_envs},), got {got}")
        if not mask.any():
            raise ValueError("options['reset_mask'] resets no environment (every entry False)")
        return mask

    def step(self, actions: Any):
        joint = _joint_actions(actions, self.sim)
        if self.autoreset_mode == AutoresetMode.DISABLED and self._needs_reset.any():
            raise RuntimeError(f"environment(s) {np.flatnonzero(self._needs_reset).tolist()} finished their episode: "
                               "reset them (reset(options={'reset_mask': mask})) before stepping "
                               "(autoreset_mode=DISABLED)")
        joint[self._needs_reset] = 0.0
        rewards = self.sim.step(joint)
        truncated = self.sim.truncated()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            restarting = np.flatnonzero(self._needs_reset)
            if len(restarting):
                self.sim.reset(seeds=self._fresh_seeds(len(restarting)), env_indices=restarting)
                rewards[restarting] = 0.0
                truncated[restarting] = False
            self._needs_reset = truncated.copy()
            infos = {}
        elif self.autoreset_mode == AutoresetMode.SAME_STEP:
            infos = self._restart_finished(truncated)
        else:
            self._needs_reset = truncated.copy()
            infos = {}
        terminated = np.zeros(self.num_envs, dtype=bool)
        return self._observations(), rewards, terminated, truncated, {**infos, **self._info()}

    def _restart_finished(self, finished: np.ndarray) -> dict:
        """SAME_STEP: reset the `finished` environments now; their last observations and infos as
        Gymnasium's vector envs report them."""
        done = np.flatnonzero(finished)
        if not len(done):
            return {}
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_obs[done] = list(self._observations()[done])
        final_info = {key: np.where(finished, value, 0) for key, value in self._info().items() if key[0] != "_"}
        final_info.update({f"_{key}": finished.copy() for key in list(final_info)})
        self.sim.reset(seeds=self._fresh_seeds(len(done)), env_indices=done)
        return {"final_obs": final_obs, "_final_obs": finished.copy(), "final_info": final_info,
                "_final_info": finished.copy()}

    def _fresh_seeds(self, count: int) -> list[int]:
        return [int(s) for s in self._seed_source.integers(2**63 - 1, size=count)]

    def _observations(self) -> np.ndarray:
        return self.sim.features().reshape(self.num_envs, -1)

    def _info(self) -> dict:
        every = np.ones(self.num_envs, dtype=bool)
        return {"coverage_reward": self.sim.reward.copy(), "_coverage_reward": every,
                "peaks_covered": self.sim.peaks_covered(), "_peaks_covered": every.copy()}
