"""`CoverageEnv`: the multi-robot coverage task as a PettingZoo `ParallelEnv` (thin over `sim`)."""

from __future__ import annotations

import warnings
from collections import deque
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from coverage_env.config import CoverageConfig
from coverage_env.geometry import neighbour_lists
from coverage_env.oracle import Oracle
from coverage_env.sim import CoverageSim

#: Number of most recent positions (the current one included) kept in `CoverageEnv.trails`.
TRAIL_LENGTH = 65

#: dtype kinds accepted as actions: bool, signed / unsigned integer, float (not str, object, complex).
_NUMERIC_KINDS = "biuf"


class CoverageEnv(ParallelEnv):
    """
    ## Description
    N robots with single-integrator dynamics p_{t+1} = p_t + u_t cover a planar domain (default the
    8 x 40 rectangle [0, 8] x [0, 40]) whose importance density φ is a normalized mixture of
    Gaussian peaks, redrawn every episode. Robot i senses φ inside a disk of radius r and knows the
    relative positions of its Voronoi neighbours. The team is rewarded by the coverage quality

        J(p) = -Σ_i ∫_{V_i} ||p_i - q||² φ(q) dq

    over the Voronoi partition {V_i}. This is the setting of Gosrich et al., "Coverage Control in
    Multi-Robot Systems via Graph Neural Networks" (ICRA 2022).

    ## Action Space
    Each agent's action is a `Box(-max_speed, max_speed, (2,), float32)`: the displacement u_i for
    this step. Actions longer than `max_speed` (in Euclidean norm) are scaled down to that length,
    so the box's corners are legal but clipped. Robots stop at the domain's boundary (and at the
    walls of a non-convex domain). NaN or inf entries, a wrong shape, or a missing or unknown agent
    raise `ValueError` naming the agent; the state is left untouched.

    ## Observation Space
    `obs_mode="paper"` (default): `Box(3,)` float32 [p_i - c_i(r), m_i(r)], the features Lloyd's
    algorithm and the paper's GNN use: the offset from the centroid c_i(r) and the mass m_i(r) of
    V_i ∩ disk(p_i, r). |p - c| is bounded by the domain's extent and m by [0, 1]. A robot whose
    cell ∩ disk carries no mass has c = p.

    `obs_mode="dict"`: a `Dict` with "features" (the Box(3) above), "neighbours"
    (Box(max_neighbours, 2), displacements p_j - p_i to the nearest Voronoi neighbours, zero
    padded) and "neighbour_mask" (MultiBinary(max_neighbours)).

    `obs_mode="maps"` (with `memory`, e.g. ``coverage_env/CoverageControl-v0``): a `Dict` with
    "features" and "maps", Box(MAP_CHANNELS, obs_map_size, obs_map_size) float32
    (`coverage_env.sim.MAP_CHANNELS`), LPAC's perception input: the explored local map
    (CoverageControl's units: the largest density pixel is 1), the neighbours within
    `comm_radius` as relative x and y channels (Δ / comm_radius), and the boundary; and the share
    of the window the robot has explored; see `CoverageSim.map_observations`.

    With `memory` (``coverage_env/CoverageControl-v0``) the features are those of the robot's
    explored map over its local Voronoi cell (the robots within `comm_radius`, clipped to its
    `local_map_size` window), CoverageControl's DecentralizedCVT goal; a cell without mass has
    CoverageControl's fallback centroid (the mean of its polygon's vertices). With
    ``sensor="square"`` the sensed cell is V_i ∩ the square of side `sensor_size`.

    `infos[agent]` holds "neighbours" (agent names), "displacements" ((deg, 2) p_j - p_i), "mass"
    and "centroid". `graph()` returns the whole Voronoi-neighbour (Delaunay) graph with edge weights
    C·||p_i - p_j||; `state()` the global state (all positions and features) in `state_space`.
    `area_offsets()` returns every robot's p_i - g_i, g_i the centroid by area of V_i ∩ disk(p_i, r),
    on demand: the extra input of GNNs built with ``area_offsets=True`` (beyond the paper).
    `trails` holds the last `TRAIL_LENGTH` joint positions, (N, 2) each, that the renderer draws.

    ## Rewards
    Every agent receives the same team reward: J(p_t) after each step (`reward_mode="coverage"`),
    or its change J(p_t) - J(p_{t-1}) (`reward_mode="delta"`). J <= 0; larger is better.

    ## Starting State
    Robots start clustered: uniformly in a disk of radius `init_spread` whose centre is uniform in
    the domain (the disk kept inside). `reset(options={"positions": array (N, 2)})` starts from
    given positions instead, so that controllers can be compared from identical conditions.

    ## Episode End
    No termination (robots never fail). Every agent is truncated after `max_cycles` steps (64).

    ## Arguments
    `CoverageEnv(render_mode=None, config=None, **fields)`: `fields` are any `CoverageConfig`
    fields (that class's docstrings list and explain them); an unknown one raises `TypeError` (as
    Python does), an invalid value `ValueError`. With a finite `comm_radius` the graph (infos, dict
    observations, `graph()`) keeps only Voronoi neighbours closer than it.
    With `position_noise` every observation, info and `graph()` is built from the robots' noisy
    position estimates (`CoverageSim.estimates`); `positions`, the rewards and the renderer are the
    truth.
    `render_mode` is "rgb_array" or "human".

    ## Privileged Information
    `oracle()` returns the density raster, the domain and the mixture parameters (an `Oracle`): the
    one documented door for the clairvoyant expert, evaluation and tests. Policies meant to be
    decentralized read only observations and infos.

    ## Version History
    * v0: initial release. ``coverage_env/CoverageControl-v0``: this env with
      `CoverageConfig.coveragecontrol()` (CoverageControl 1.3.1's task, see
      `coverage_env.coveragecontrol`).
    """

    metadata = {"name": "coverage_v0", "render_modes": ["human", "rgb_array"], "render_fps": 8, "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, config: CoverageConfig | None = None, **fields: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r}: must be one of {self.metadata['render_modes']} or None")
        # Build the config here: every keyword must be a CoverageConfig field (n_envs is not one).
        if config is None or fields:
            config = CoverageConfig.from_kwargs(**fields) if config is None else config.replace(**fields)
        self.sim = CoverageSim(config, n_envs=1)
        self.config = self.sim.config
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(self.config.n_robots)]
        self.agents: list[str] = []
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        self._names = np.array(self.possible_agents, dtype=object)
        self._observation_space = self._make_observation_space()
        max_speed = np.float32(self.config.max_speed)
        self._action_space = spaces.Box(-max_speed, max_speed, shape=(2,), dtype=np.float32)
        n = self.config.n_robots
        low, high = self.sim.feature_bounds()
        x0, y0, x1, y1 = self.sim.domain.bounds
        self.state_space = spaces.Box(
            low=np.concatenate([np.tile([x0, y0], n), np.tile(low, n)]).astype(np.float32),
            high=np.concatenate([np.tile([x1, y1], n), np.tile(high, n)]).astype(np.float32),
            dtype=np.float32,
        )
        self.trails: deque[np.ndarray] = deque(maxlen=TRAIL_LENGTH)
        self._renderer = None

    # ---------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Space:
        self._check_agent(agent)
        return self._action_space

    def _make_observation_space(self) -> spaces.Space:
        low, high = self.sim.feature_bounds()
        features = spaces.Box(low, high, dtype=np.float32)
        if self.config.obs_mode == "paper":
            return features
        if self.config.obs_mode == "maps":
            low, high = self.sim.map_bounds()
            return spaces.Dict({"features": features, "maps": spaces.Box(low, high, dtype=np.float32)})
        k = self.config.max_neighbours
        x0, y0, x1, y1 = self.sim.domain.bounds
        reach = np.array([x1 - x0, y1 - y0], dtype=np.float32)
        return spaces.Dict(
            {
                "features": features,
                "neighbours": spaces.Box(-np.tile(reach, (k, 1)), np.tile(reach, (k, 1)), dtype=np.float32),
                "neighbour_mask": spaces.MultiBinary(k),
            }
        )

    # ------------------------------------------------------------- episodes
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        options = dict(options or {})
        positions = options.pop("positions", None)
        if options:
            warnings.warn(f"CoverageEnv.reset ignores unknown option(s) {sorted(options)}; known: ['positions']")
        self.sim.reset(seeds=[seed], positions=positions)
        self.agents = list(self.possible_agents)
        self.trails.clear()
        self.trails.append(self.positions)
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        joint = self.validate_actions(actions)
        reward = float(self.sim._advance(joint[None])[0])
        self.trails.append(self.positions)
        truncated = bool(self.sim.truncated()[0])
        agents = self.agents
        observations, infos = self._observations(), self._infos()
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, truncated)
        if truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def validate_actions(self, actions: dict[str, Any]) -> np.ndarray:
        """(N, 2) float64 joint action, or `ValueError` naming the agent and the problem."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}")
        if len(actions) == len(self.agents):
            try:
                joint = np.array([actions[agent] for agent in self.agents])
                if joint.dtype.kind in _NUMERIC_KINDS and joint.shape == (len(self.agents), 2):
                    joint = joint.astype(np.float64)
                    if np.isfinite(joint).all():
                        return joint
            except (KeyError, TypeError, ValueError):
                pass
        raise self._action_error(actions)

    def _action_error(self, actions: dict[str, Any]) -> ValueError:
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            return ValueError(f"actions for unknown or finished agent(s) {unknown}")
        for agent in self.agents:
            if agent not in actions:
                return ValueError(f"action missing for agent {agent!r}")
            try:
                action = np.asarray(actions[agent])
                if action.dtype.kind not in _NUMERIC_KINDS:  # strings, None, objects, complex
                    raise TypeError
                action = action.astype(np.float64)
            except (TypeError, ValueError):
                return ValueError(f"action of agent {agent!r} is not numeric: {actions[agent]!r}")
            if action.shape != (2,):
                return ValueError(f"action of agent {agent!r} has shape {action.shape}, expected (2,)")
            if not np.all(np.isfinite(action)):
                return ValueError(f"action of agent {agent!r} is not finite: {action.tolist()}")
        return ValueError(f"actions must map each live agent to a finite (2,) number array, got {actions!r}")

    # ------------------------------------------------------------ read-outs
    @property
    def positions(self) -> np.ndarray:
        """(N, 2) robot positions (a copy)."""
        return self.sim.positions[0].copy()

    @property
    def coverage_reward(self) -> float:
        """J(p) at the current positions."""
        return float(self.sim.reward[0])

    def peaks_covered(self) -> float:
        """Fraction of the mixture's peaks within `sensing_radius` of some robot."""
        return float(self.sim.peaks_covered()[0])

    def area_offsets(self) -> np.ndarray:
        """(N, 2) each robot's p - g (see `coverage_env.sim`), computed on demand: a local quantity
        (its own cell ∩ disk), for controllers that take it as an input."""
        return self.sim.area_offsets()[0]

    def graph(self) -> tuple[np.ndarray, np.ndarray]:
        """Voronoi-neighbour (Delaunay) graph: edge index (2, E), both directions, and weights
        C·||p_i - p_j|| (E,), C = `sim.edge_scale` (`edge_scale` or sqrt(N / area))."""
        return self.sim.graph(0)

    def state(self) -> np.ndarray:
        """Global state: all positions (2N) then all features (3N), float32, in `state_space`."""
        return np.concatenate([self.sim.positions[0].ravel(), self.sim.features()[0].ravel()]).astype(np.float32)

    def oracle(self) -> Oracle:
        """The density, domain and mixture of the current episode (see `Oracle`)."""
        return self.sim.oracle(0)

    def _observations(self) -> dict[str, Any]:
        features = self.sim.features()[0]
        if self.config.obs_mode == "paper":
            return dict(zip(self.possible_agents, features))
        if self.config.obs_mode == "maps":
            maps = self.sim.map_observations()[0]
            return {agent: {"features": features[self._index[agent]], "maps": maps[self._index[agent]]}
                    for agent in self.agents}
        k = self.config.max_neighbours
        adjacency = self.sim.observed.adjacency[0]
        positions = self.sim.estimates[0]
        observations = {}
        for agent in self.agents:
            i = self._index[agent]
            neighbours = np.flatnonzero(adjacency[i])
            offsets = positions[neighbours] - positions[i]
            nearest = np.argsort(np.linalg.norm(offsets, axis=-1), kind="stable")[:k]
            padded = np.zeros((k, 2), dtype=np.float32)
            padded[: len(nearest)] = offsets[nearest]
            mask = np.zeros(k, dtype=np.int8)
            mask[: len(nearest)] = 1
            observations[agent] = {"features": features[i], "neighbours": padded, "neighbour_mask": mask}
        return observations

    def _infos(self) -> dict[str, dict]:
        moments = self.sim.observed
        starts, targets, displacements = neighbour_lists(moments.adjacency[0], self.sim.estimates[0])
        names = self._names[targets].tolist()
        rows = zip(self.possible_agents, starts, starts[1:], moments.mass[0].tolist(), moments.centroid[0].copy())
        return {
            agent: {"neighbours": names[a:b], "displacements": displacements[a:b], "mass": mass, "centroid": centroid}
            for agent, a, b, mass, centroid in rows
        }

    def _check_agent(self, agent: str) -> None:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; agents are robot_0 .. robot_{self.config.n_robots - 1}")

    # ------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from coverage_env.rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.render(self)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
