"""`GNNPolicy`: a `CoverageGNN` behind the policy protocol of `policies.base`."""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from coverage_env.config import is_real
from coverage_env.extras import require
from coverage_env.sim import limit_speed
from policies.base import features_of
from policies.gnn import checkpoint
from policies.gnn.config import N_FEATURES
from policies.gnn.model import (
    CoverageGNN,
    shift_operator,
    shift_operator_from_neighbours,
)

torch = require("torch")


class GNNPolicy:
    """Decentralized GNN controller behind the policy protocol of `policies.base.Policy`.

    * `reset(env)`: stores the agent order (``env.possible_agents``) and the robots' own speed limit
      (``env.config.max_speed``); nothing privileged is read.
    * `act(observations, infos)`: for the plain PettingZoo loop. Robot i's feature row comes from its
      own observation, row i of S from its own ``infos[agent]["neighbours"]`` and
      ``["displacements"]`` (`shift_operator_from_neighbours`), so only local information is used.
      Returns ``{agent: np.ndarray (2,) float32}`` for every agent in `observations`.
    * `act_batch(features, adjacency, positions)`: (B, N, F), (B, N, N), (B, N, 2) -> (B, N, 2)
      float32, F = ``model.config.n_features``, for running over a `CoverageSim`; `act_batch(sim)`
      (the protocol's form) reads ``sim.features()``, ``sim.observed.adjacency`` and
      ``sim.estimates`` (the true positions without ``position_noise``). `reset_batch(sim)` stores ``sim.config.max_speed``.
    * A model with ``config.area_offsets`` also reads each robot's p - g: from
      ``env.area_offsets()`` in `act` (the env given to `reset`), from ``sim.area_offsets()`` in
      `act_batch(sim)`.
    * A model with perception (``config.perception="cnn"``) also reads each robot's map
      observation: ``observations[agent]["maps"]`` in `act` (an env with ``obs_mode="maps"``),
      ``sim.map_observations()`` in `act_batch(sim)`.

    Actions are the network outputs times `action_gain` (default 1), scaled down to norm
    ``max_speed`` (as `LloydPolicy` does; the env would do the same), once `reset`/`reset_batch` has
    told the policy its limit; before that ``max_speed`` is inf and the raw outputs are returned.
    A gain above 1 undoes the shrinkage of a network trained by mean squared error on actions it
    cannot fully predict: where the expert's goal is ambiguous the regression learns the average of
    its max-speed moves, a shorter vector. The shipped checkpoints carry the gain selected for them
    on held-out episodes (``metadata["action_gain"]``, see `imitation.gain`), and
    `from_checkpoint`/`pretrained` adopt it unless given one. `communication` (default True)
    governs every call and overrides the model's own flag; None adopts ``model.communication``.
    After `from_checkpoint`/`pretrained`, `metadata` holds the checkpoint's metadata.

    `edge_radius` (default None) makes the edge weights relative to the communication range: on
    an env whose ``comm_radius`` is R the policy uses C · edge_radius / R in place of the model's C
    (``config.shift_scale``), so S_ij = C · edge_radius · d_ij / R, as it was at training on
    R = edge_radius. A checkpoint's ``metadata["edge_radius"]`` is adopted as the gain is.
    Without it a model trained on one radius sees edge weights and neighbour counts grow together
    on a larger one.

    The network runs in float64, graph by graph (``per_graph=True``), on a float64 copy of the
    model's weights that the policy makes at its first action and remakes whenever a parameter of
    `model` has changed since (e.g. a training step): a state gets the same actions in `act` and
    `act_batch`, whatever the batch size and torch's thread count (see the module doc).
    """

    def __init__(self, model: CoverageGNN, communication: bool | None = True, action_gain: float = 1.0,
                 edge_radius: float | None = None) -> None:
        if not isinstance(model, CoverageGNN):
            raise ValueError(f"model must be a CoverageGNN, got {type(model).__name__}")
        for name, value in (("action_gain", action_gain), ("edge_radius", 1.0 if edge_radius is None else edge_radius)):
            if not (is_real(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r}: must be a finite number > 0")
        self.edge_radius = None if edge_radius is None else float(edge_radius)
        self.shift_scale = model.config.shift_scale  # C, until reset tells the communication range
        self.model = model  # no mode-dependent layers: train/eval mode is irrelevant
        self.communication = model.communication if communication is None else bool(communication)
        self.action_gain = float(action_gain)
        self.agents: list[str] | None = None
        self.max_speed = math.inf
        self.metadata: dict[str, Any] | None = None
        self._env: Any = None
        self._float64: tuple[tuple, CoverageGNN] | None = None  # (weights' identity, float64 copy)

    # -- construction
    @classmethod
    def from_checkpoint(
        cls, path: str | Path, communication: bool | None = True, expected_config: Any = None, map_location: Any = "cpu",
        action_gain: float | None = None,
    ) -> "GNNPolicy":
        """Load a checkpoint written by `save_checkpoint` (see `load_checkpoint`). `action_gain`
        None adopts the checkpoint's ``metadata["action_gain"]`` (1 where it has none)."""
        model, metadata = checkpoint.load_checkpoint(path, expected_config=expected_config, map_location=map_location)
        gain = metadata.get("action_gain", 1.0) if action_gain is None else action_gain
        policy = cls(model, communication=communication, action_gain=gain, edge_radius=metadata.get("edge_radius"))
        policy.metadata = metadata
        return policy

    @classmethod
    def pretrained(
        cls, name: str, communication: bool | None = True, directory: str | Path | None = None, expected_config: Any = None,
        action_gain: float | None = None,
    ) -> "GNNPolicy":
        """A shipped checkpoint ``{directory}/{name}.pt`` (default `CHECKPOINT_DIR`), e.g. "paper-k2",
        with its selected action gain unless `action_gain` is given.

        An unknown name raises `ValueError` listing the available ones.
        """
        directory = Path(checkpoint.CHECKPOINT_DIR if directory is None else directory)
        available = checkpoint.available_checkpoints(directory)
        if name not in available:
            listing = ", ".join(repr(a) for a in available) if available else "none (no checkpoints installed)"
            raise ValueError(f"unknown pretrained GNN {name!r} in {directory}; available: {listing}")
        return cls.from_checkpoint(directory / f"{name}.pt", communication=communication, expected_config=expected_config,
                                   action_gain=action_gain)

    def copy(self, communication: bool | None = None, action_gain: float | None = None) -> "GNNPolicy":
        """A fresh policy around the same weights, with this one's action gain, edge radius and
        metadata, and communication (e.g. ``copy(communication=False)``: the ablation) and action
        gain as given."""
        policy = GNNPolicy(self.model, communication=self.communication if communication is None else communication,
                           action_gain=self.action_gain if action_gain is None else action_gain,
                           edge_radius=self.edge_radius)
        policy.metadata = self.metadata
        return policy

    # -- protocol
    def set_communication(self, enabled: bool) -> None:
        """Enable or ablate (S = 0) inter-robot communication for subsequent actions."""
        self.communication = bool(enabled)

    def reset(self, env: Any) -> None:
        """Remember `env`'s agent order and the robots' speed limit; nothing privileged is read.
        A model with area offsets also keeps `env`, to ask it for them at every step."""
        self.agents = list(env.possible_agents)
        config = _config_of(env)
        self.max_speed = math.inf if config is None else float(config.max_speed)
        self._set_shift_scale(config)
        self._env = env if self.model.config.area_offsets else None

    def reset_batch(self, sim: Any) -> None:
        """Remember the speed limit of the robots of `sim` (a `CoverageSim`) and its
        communication range (for `edge_radius`)."""
        self.max_speed = float(sim.config.max_speed)
        self._set_shift_scale(sim.config)

    def _set_shift_scale(self, config: Any) -> None:
        """C for an env of `config` (`relative_shift_scale`). Refuses an env whose map observations
        are not the model's size."""
        size = getattr(config, "obs_map_size", None)
        if self.model.config.takes_maps and size is not None and size != self.model.config.map_size:
            raise ValueError(f"this GNN reads {self.model.config.map_size}x{self.model.config.map_size} maps "
                             f"(GNNConfig.map_size), but the env's obs_map_size is {size}")
        self.shift_scale = relative_shift_scale(self.model.config.shift_scale, self.edge_radius, config)

    def act(self, observations: Mapping[str, Any], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, np.ndarray]:
        agents = list(observations)
        if not agents:
            return {}
        order = self.agents if self.agents is not None else agents
        index = {name: i for i, name in enumerate(order)}
        missing = [a for a in agents if a not in index]
        if missing:
            raise ValueError(f"agents {missing} are not among those seen at reset(): {order}")
        n = len(order)
        features = np.zeros((n, self.model.config.n_features), dtype=np.float32)
        if self.model.config.area_offsets:
            if self._env is None:
                raise ValueError("this GNN takes area offsets: call reset(env) with the env before act()")
            features[:, N_FEATURES:] = self._env.area_offsets()  # rows in possible_agents order
        neighbours: list[list[int]] = [[] for _ in range(n)]
        displacements: list[np.ndarray] = [np.zeros((0, 2)) for _ in range(n)]
        for agent in agents:
            i = index[agent]
            features[i, :N_FEATURES] = np.asarray(features_of(observations[agent]), dtype=np.float32).reshape(N_FEATURES)
            info = infos[agent]
            names = list(info["neighbours"])
            disp = np.asarray(info["displacements"], dtype=np.float64).reshape(-1, 2)
            keep = [k for k, name in enumerate(names) if name in observations]  # messages only from live robots
            neighbours[i] = [index[names[k]] for k in keep]
            displacements[i] = disp[keep]
        shift = shift_operator_from_neighbours(neighbours, displacements, self.shift_scale, torch.float64)
        maps = None
        if self.model.config.takes_maps:
            if not all(isinstance(observations[a], Mapping) and "maps" in observations[a] for a in agents):
                raise ValueError("this GNN takes map observations: make the env with obs_mode='maps'")
            first = np.asarray(observations[agents[0]]["maps"])
            maps = np.zeros((n,) + first.shape, dtype=np.float32)
            for agent in agents:
                maps[index[agent]] = observations[agent]["maps"]
            maps = maps[None]
        actions = self._run(features[None], shift[None], maps)[0]
        return {agent: actions[index[agent]].copy() for agent in agents}

    def act_batch(self, features: Any, adjacency: Any = None, positions: Any = None, maps: Any = None) -> np.ndarray:
        """Batched actions: features (B, N, F), F = ``model.config.n_features``, adjacency (B, N, N),
        positions (B, N, 2) and, for a model with perception, maps (B, N, C, S, S) -> (B, N, 2)
        float32 (unbatched (N, ...) inputs give (N, 2)); or `act_batch(sim)` for a `CoverageSim`
        (the maps are then ``sim.map_observations()``)."""
        if adjacency is None and positions is None and hasattr(features, "moments"):
            sim = features
            features, adjacency, positions = sim.features(), sim.observed.adjacency, sim.estimates
            if self.model.config.area_offsets:
                features = np.concatenate([features, sim.area_offsets()], axis=-1)
            if self.model.config.takes_maps:
                if not sim.config.memory:
                    raise ValueError("this GNN takes map observations: the sim's config needs memory=True "
                                     "(as obs_mode='maps' does)")
                maps = sim.map_observations()
        if adjacency is None or positions is None:
            raise ValueError("act_batch needs (features, adjacency, positions), or a CoverageSim alone")
        if (maps is None) == self.model.config.takes_maps:
            raise ValueError("this GNN takes map observations: pass maps=" if maps is None
                             else "this GNN has no perception: it takes no maps")
        features = torch.as_tensor(features)
        unbatched = features.dim() == 2
        shift = shift_operator(adjacency, positions, self.shift_scale, torch.float64)
        if unbatched:
            features, shift = features[None], shift[None]
            maps = None if maps is None else np.asarray(maps)[None]
        actions = self._run(features, shift, maps)
        return actions[0] if unbatched else actions

    def _run(self, features: Any, shift: torch.Tensor, maps: Any = None) -> np.ndarray:
        """Speed-limited actions (B, N, 2) for features (B, N, F), float64 S (B, N, N) and, for a
        model with perception, maps (B, N, C, S, S)."""
        model = self._float64_model()
        device = next(model.parameters()).device
        x = torch.as_tensor(features).to(device, torch.float64)
        if maps is not None:
            maps = torch.as_tensor(np.asarray(maps)).to(device, torch.float64)
        with torch.no_grad():
            out = model(x, shift.to(device, torch.float64), communication=self.communication, per_graph=True,
                        maps=maps)
        out = out.cpu().numpy() * self.action_gain
        return limit_speed(out, self.max_speed, np.float32)

    def _float64_model(self) -> CoverageGNN:
        """The float64 copy of `model`, remade when a parameter was replaced or changed in place
        (its storage or its version counter differs)."""
        identity = tuple((p.data_ptr(), p._version, p.device) for p in self.model.parameters())
        if self._float64 is None or self._float64[0] != identity:
            self._float64 = identity, copy.deepcopy(self.model).to(torch.float64).requires_grad_(False)
        return self._float64[1]


def relative_shift_scale(shift_scale: float, edge_radius: float | None, config: Any) -> float:
    """The shift-operator constant a model of constant `shift_scale` (C) uses on an env of
    `config`: C, or with `edge_radius` C · edge_radius / comm_radius; `ValueError` for an
    `edge_radius` on an env of infinite range."""
    if edge_radius is None:
        return shift_scale
    radius = getattr(config, "comm_radius", math.inf)
    if not math.isfinite(radius):
        raise ValueError(f"this GNN's edge weights are relative to the communication range (edge_radius="
                         f"{edge_radius}), but the env's comm_radius is {radius}")
    return shift_scale * edge_radius / radius


def _config_of(env: Any) -> Any:
    """``env.config`` (through wrappers), else None."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        config = getattr(candidate, "config", None)
        if config is not None and hasattr(config, "max_speed"):
            return config
    return None

