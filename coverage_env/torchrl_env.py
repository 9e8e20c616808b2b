"""`CoverageTorchRLEnv`: B coverage environments as one batched TorchRL `EnvBase` over a `CoverageSim`.

Needs the ``[torchrl]`` extra (torchrl, tensordict), imported when this module is imported::

    from coverage_env import RL_FIELDS
    from coverage_env.torchrl_env import CoverageTorchRLEnv
    env = CoverageTorchRLEnv(num_envs=256, **RL_FIELDS)   # the task of coverage_env/CoverageRL-v0
    env.set_seed(0)                      # environment b's first episode has seed 0 + b
    rollout = env.rollout(64, policy)    # (256, 64) steps; or torchrl.collectors.Collector (auto-reset)

(torchrl 0.15 names its single-process collector `Collector`, formerly `SyncDataCollector`; and
`rollout` takes a probabilistic policy's mean unless run under
``set_exploration_type(ExplorationType.RANDOM)``, as `imitation.rl` does.)

One `step` moves all B environments with one `CoverageSim.step` (no per-environment Python loop).
The layout follows TorchRL's multi-agent convention (its `VmasEnv`): `n_agents`, `group_map`, one
group whose entries have batch shape (B, N), named "robot" (``group=`` renames it; "robot" is what
TorchRL's `PettingZooWrapper` calls the agents robot_0 ... of the PettingZoo env, so switching
between the two routes changes only the construction), and the done flags at the top level only,
which TorchRL's multi-agent recipes expand to the group's reward shape themselves (their
``DoneTransform``):

======================================  ================  ================================================
key                                     shape             meaning
======================================  ================  ================================================
("robot", "observation")                (B, N, 3) f32     [p - c(r), m(r)], the paper's input (`CoverageSim.features`)
("robot", "area_offsets")               (B, N, 2) f32     p - g (`CoverageSim.area_offsets`; `area_offsets=False` leaves it out)
("robot", "maps")                       (B, N, 5, S, S)   LPAC's map observations (`CoverageSim.map_observations`,
                                        f32               S = ``obs_map_size``), only for ``obs_mode="maps"``; bounds
                                                          `CoverageSim.map_bounds`, as the PettingZoo env's "maps" Box
("robot", "action")                     (B, N, 2) f32     displacement, scaled down to ``max_speed`` by the sim
("robot", "reward")                     (B, N, 1) f32     the team reward (every robot the same), ``reward_mode``;
                                                          with ``robot_rewards=True`` robot i's own term of it:
                                                          -(cost_i(t) - cost_i(t-1)) ("delta") or -cost_i(t)
                                                          ("coverage"), cost_i = `CellMoments.cost` of its cell;
                                                          times ``reward_scale``
"done"/"terminated"/"truncated"         (B, 1) bool       robots never fail, so terminated is False and truncated =
                                                          done = the episode reached ``max_cycles``
"adjacency"                             (B, N, N) bool    Voronoi (Delaunay) neighbours, the GNN's graph (as observed)
"positions"                             (B, N, 2) f64     the robots' position estimates (`CoverageSim.estimates`,
                                                          the GNN's edge weights C‖pᵢ − pⱼ‖)
"state"                                 (B, 5N+2+4K)      global state for a centralized critic (float32): positions
                                                          (2N, divided by the domain's larger extent), features
                                                          (3N), t / T, J / 100, and the privileged density: the K
                                                          mixture means (2K, scaled as the positions), widths (K)
                                                          and weights (K) (K = 0 for a user raster)
"coverage"                              (B, 1) f64        the coverage J at the current positions
======================================  ================  ================================================

Resetting: `reset()` resets every environment; a tensordict with ``"_reset"`` (B, 1) resets those
environments only, which is what TorchRL's collectors do when an episode ends (auto-reset).
Seeding: `set_seed(s)` makes the next reset of environment b start the episode of seed s + b
(`CoverageSim.reset`'s per-environment seed,
so the episode is the one `CoverageEnv.reset(seed=s + b)` and `benchmarks.evaluate` give, whatever
B is); later resets of b keep drawing from b's own generator. `reset_with_seeds(seeds)` starts the
episodes of given seeds (a fixed validation set).

Rendering: ``render(mode="rgb_array", env_index=b)`` draws environment b as `CoverageEnv.render`
does (`coverage_env.rendering`, the ``[render]`` extra); ``mode="human"`` shows it in a window.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from coverage_env.config import CoverageConfig
from coverage_env.env import TRAIL_LENGTH, CoverageEnv
from coverage_env.extras import require
from coverage_env.sim import CoverageSim

torch = require("torch")
tensordict = require("tensordict")
require("torchrl")
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Categorical, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

__all__ = ["GROUP", "CoverageTorchRLEnv", "STATE_J_SCALE"]

#: The default name of the agent group: TorchRL's `PettingZooWrapper` groups agents "robot_<i>" as "robot".
GROUP = "robot"
#: J is divided by this in "state" (J of the paper config is about -50 .. -400).
STATE_J_SCALE = 100.0


class CoverageTorchRLEnv(EnvBase):
    """B coverage environments of one `CoverageConfig` as a batched TorchRL env (see the module doc);
    a config with ``obs_mode="maps"`` adds (group, "maps").

    Args:
        config: the env config (default the paper's); `fields` replace its fields (e.g. ``reward_mode``).
        num_envs: B.
        area_offsets: also return (group, "area_offsets") (costs about a third of a step at B = 256).
        robot_rewards: make (group, "reward") each robot's own term of the team reward instead of
            the team reward itself: J = -Σ_i cost_i, cost_i = ∫_{V_i} ||p_i - q||² φ(q) dq the cost
            of robot i's Voronoi cell (`CellMoments.cost`), and robot i is rewarded -cost_i(t)
            ("coverage") or -(cost_i(t) - cost_i(t-1)) ("delta", the previous costs kept per
            environment since its reset), times ``reward_scale``. Summed over the robots, the team
            reward (up to float rounding).
        group: the name of the agent group in every tensordict (TorchRL's VMAS recipes use "agents").
        device: torch device of the tensors (the sim runs on the CPU in numpy).
    """

    def __init__(self, config: CoverageConfig | None = None, num_envs: int = 1, area_offsets: bool = True,
                 robot_rewards: bool = False, group: str = GROUP, device: Any = "cpu", **fields: Any) -> None:
        if not isinstance(group, str) or not group or group in _TOP_LEVEL_KEYS:
            raise ValueError(f"group={group!r}: must be a non-empty string other than {sorted(_TOP_LEVEL_KEYS)}")
        sim = CoverageSim(config, n_envs=num_envs, **fields)  # builds and checks the config and B
        super().__init__(device=device, batch_size=torch.Size([sim.n_envs]), allow_done_after_reset=False)
        self.sim, self.config = sim, sim.config
        self.num_envs = sim.n_envs
        self.n_robots = sim.config.n_robots
        self.group = group
        #: TorchRL's multi-agent convention: group name -> agent names (those of the PettingZoo env).
        self.group_map = {group: [f"robot_{i}" for i in range(self.n_robots)]}
        self._renderer = None
        self._trails: np.ndarray | None = None  # (B, TRAIL_LENGTH, N, 2) ring of positions, from the first render
        self.with_area_offsets = bool(area_offsets)
        self.robot_rewards = bool(robot_rewards)
        self._costs = np.zeros((self.num_envs, self.n_robots))  # robot_rewards: the last reset's or step's cell costs
        self.with_maps = sim.config.obs_mode == "maps"
        x0, y0, x1, y1 = self.sim.domain.bounds
        self.position_scale = float(max(x1 - x0, y1 - y0))
        self._next_seeds: list[int | None] = [None] * self.num_envs
        self._make_specs()

    # ------------------------------------------------------------------ specs
    @property
    def n_agents(self) -> int:
        """The number of robots N (TorchRL's name for it)."""
        return self.n_robots

    @property
    def state_size(self) -> int:
        return 5 * self.n_robots + 2 + 4 * self.sim.means.shape[1]

    def _make_specs(self) -> None:
        b, n, dev = self.num_envs, self.n_robots, self.device
        low, high = self.sim.feature_bounds()
        robots = {
            "observation": Bounded(torch.as_tensor(low).expand(b, n, 3).clone(),
                                   torch.as_tensor(high).expand(b, n, 3).clone(), shape=(b, n, 3),
                                   dtype=torch.float32, device=dev),
        }
        if self.with_area_offsets:
            robots["area_offsets"] = Unbounded(shape=(b, n, 2), dtype=torch.float32, device=dev)
        if self.with_maps:
            # TorchRL keeps one robot's bounds, but building the spec briefly holds them at (B, N, 5, S, S)
            low, high = (torch.as_tensor(bound).expand(b, n, *bound.shape) for bound in self.sim.map_bounds())
            robots["maps"] = Bounded(low, high, shape=low.shape, dtype=torch.float32, device=dev)
        self.observation_spec = Composite(
            {
                self.group: Composite(robots, shape=(b, n), device=dev),
                "adjacency": Categorical(2, shape=(b, n, n), dtype=torch.bool, device=dev),
                "positions": Unbounded(shape=(b, n, 2), dtype=torch.float64, device=dev),
                "state": Unbounded(shape=(b, self.state_size), dtype=torch.float32, device=dev),
                "coverage": Unbounded(shape=(b, 1), dtype=torch.float64, device=dev),
            },
            shape=(b,), device=dev,
        )
        speed = float(self.config.max_speed)
        self.action_spec = Composite(
            {self.group: Composite({"action": Bounded(-speed, speed, shape=(b, n, 2), dtype=torch.float32, device=dev)},
                              shape=(b, n), device=dev)},
            shape=(b,), device=dev,
        )
        self.reward_spec = Composite(
            {self.group: Composite({"reward": Unbounded(shape=(b, n, 1), dtype=torch.float32, device=dev)},
                              shape=(b, n), device=dev)},
            shape=(b,), device=dev,
        )
        self.done_spec = Composite(
            {key: Categorical(2, shape=(b, 1), dtype=torch.bool, device=dev) for key in ("done", "terminated", "truncated")},
            shape=(b,), device=dev,
        )

    # -------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._next_seeds = [None] * self.num_envs
        else:
            self._next_seeds = [int(seed) + b for b in range(self.num_envs)]

    def reset_with_seeds(self, seeds: Sequence[int]) -> TensorDictBase:
        """Reset every environment, environment b to the episode of `seeds[b]` (an integer >= 0).
        Bad seeds raise `ValueError` before any state changes (`CoverageSim.validate_seeds`)."""
        self._next_seeds = self.sim.validate_seeds(seeds, self.num_envs)
        return self.reset()

    # --------------------------------------------------------------- episodes
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        flags = None if tensordict is None else tensordict.get("_reset", None)
        indices = np.arange(self.num_envs) if flags is None else np.flatnonzero(flags.reshape(-1).cpu().numpy())
        if len(indices):
            seeds = [self._next_seeds[i] for i in indices]
            self.sim.reset(seeds=seeds, env_indices=indices)
            for i in indices:
                self._next_seeds[i] = None
            if self.robot_rewards:
                self._costs[indices] = self.sim.moments.cost[indices]
            if self._trails is not None:
                self._trails[indices] = self.sim.positions[indices, None]
        return self._observation(np.zeros(self.num_envs, dtype=bool))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((self.group, "action"))
        rewards = self.sim.step(action.detach().cpu().numpy())  # validates (finite, shape) and clips the speed
        if self.robot_rewards:
            rewards = self._robot_rewards()
        if self._trails is not None:
            self._trails[np.arange(self.num_envs), self.sim.steps % TRAIL_LENGTH] = self.sim.positions
        return self._observation(self.sim.truncated(), rewards.astype(np.float32))

    def _robot_rewards(self) -> np.ndarray:
        """(B, N) each robot's term of the team reward of the step just taken (see ``robot_rewards``);
        keeps the new cell costs for the next step."""
        cost = self.sim.moments.cost
        rewards = self._costs - cost if self.config.reward_mode == "delta" else -cost
        self._costs = cost.copy()
        return rewards * self.config.reward_scale

    def _observation(self, done: np.ndarray, rewards: np.ndarray | None = None) -> TensorDictBase:
        """The tensordict of the sim's current state: `done` (B,) bool is the episode-end flag,
        `rewards` (B,) float32 the team rewards of a step, or (B, N) the robots' own (None at reset:
        no reward entry). No tensor shares memory with the sim (its arrays are copied where the sim
        writes into them later)."""
        b, n, sim = self.num_envs, self.n_robots, self.sim
        features = sim.features()
        group = {"observation": torch.from_numpy(features)}
        if self.with_area_offsets:
            group["area_offsets"] = torch.from_numpy(sim.area_offsets())
        if self.with_maps:
            group["maps"] = torch.from_numpy(sim.map_observations())
        if rewards is not None:
            per_robot = rewards if rewards.ndim == 2 else np.repeat(rewards, n)
            group["reward"] = torch.from_numpy(per_robot.reshape(b, n, 1))
        state = np.concatenate(
            [sim.positions.reshape(b, -1) / self.position_scale, features.reshape(b, -1),
             (sim.steps / self.config.max_cycles)[:, None], sim.reward[:, None] / STATE_J_SCALE,
             sim.means.reshape(b, -1) / self.position_scale, sim.sigmas, sim.weights],
            axis=1, dtype=np.float32, casting="same_kind",
        )
        done = done.reshape(b, 1)
        out = TensorDict(
            {
                self.group: TensorDict(group, batch_size=(b, n)),
                "adjacency": torch.from_numpy(sim.observed.adjacency.copy()),
                "positions": torch.from_numpy(sim.estimates.copy()),
                "state": torch.from_numpy(state),
                "coverage": torch.from_numpy(sim.reward.reshape(b, 1).copy()),
                "done": torch.from_numpy(done),
                "terminated": torch.zeros(b, 1, dtype=torch.bool),
                "truncated": torch.from_numpy(done.copy()),
            },
            batch_size=(b,),
        )
        return out.to(self.device) if self.device is not None and self.device != torch.device("cpu") else out

    # ------------------------------------------------------------ rendering
    def render(self, mode: str = "rgb_array", env_index: int = 0, agent_index_focus: int | None = None) -> np.ndarray | None:
        """Draw environment `env_index` as `CoverageEnv.render` does: an (H, W, 3) uint8 frame for
        "rgb_array", a pygame window for "human" (None). The trails start at the first call (or at
        the episode's start, if later). `agent_index_focus` is VmasEnv's: only None, the whole
        domain, is drawn."""
        from coverage_env.rendering import RENDER_MODES, Renderer

        if mode not in RENDER_MODES:
            raise ValueError(f"render(mode={mode!r}): must be one of {RENDER_MODES}")
        if isinstance(env_index, bool) or not isinstance(env_index, (int, np.integer)) or not 0 <= env_index < self.num_envs:
            raise ValueError(f"render(env_index={env_index!r}): must be an integer in [0, {self.num_envs})")
        if agent_index_focus is not None:
            raise ValueError(f"render(agent_index_focus={agent_index_focus!r}): only None (the whole domain) is drawn")
        if self._renderer is None or self._renderer.mode != mode:
            self._close_renderer()
            self._renderer = Renderer(mode, fps=CoverageEnv.metadata["render_fps"])
        if self._trails is None:
            self._trails = np.repeat(self.sim.positions[:, None], TRAIL_LENGTH, axis=1)
        return self._renderer.render(_RenderedEnv(self, int(env_index)))

    def close(self, **kwargs: Any) -> None:
        """Close the "human" window, if `render` opened one, and the env (`EnvBase.close`)."""
        self._close_renderer()
        super().close(**kwargs)

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _trail(self, env_index: int) -> np.ndarray:
        """(K, N, 2) the positions of environment `env_index` since the trails began, oldest first."""
        step = int(self.sim.steps[env_index])
        count = min(step + 1, TRAIL_LENGTH)
        return self._trails[env_index, np.arange(step - count + 1, step + 1) % TRAIL_LENGTH]

    # -------------------------------------------------------------- helpers
    @property
    def max_speed(self) -> float:
        return float(self.config.max_speed)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(num_envs={self.num_envs}, n_robots={self.n_robots}, reward_mode={self.config.reward_mode!r})"


_TOP_LEVEL_KEYS = {"adjacency", "positions", "state", "coverage", "done", "terminated", "truncated", "_reset"}


class _RenderedEnv:
    """Environment `env_index` of a `CoverageTorchRLEnv`, read by `Renderer` as it reads a `CoverageEnv`
    (whose sim holds one environment)."""

    metadata = CoverageEnv.metadata

    def __init__(self, env: CoverageTorchRLEnv, env_index: int) -> None:
        sim, i = env.sim, env_index
        self.sim = _OneEnvironment(sim.domain, sim.density[i:i + 1], sim.steps[i:i + 1])
        self.config = env.config
        self.positions = sim.positions[i].copy()
        self.trails = env._trail(i)
        self.coverage_reward = float(sim.reward[i])
        self._peaks_covered = float(sim.peaks_covered()[i])

    def peaks_covered(self) -> float:
        return self._peaks_covered


class _OneEnvironment:
    """What `Renderer` reads of a sim: its domain and environment 0's density and step count."""

    def __init__(self, domain: Any, density: np.ndarray, steps: np.ndarray) -> None:
        self.domain, self.density, self.steps = domain, density, steps
