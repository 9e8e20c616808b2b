"""The paper's decentralized GNN coverage controller (Gosrich et al., ICRA 2022, Sec. IV).

Architecture (`CoverageGNN`, every hyperparameter in `GNNConfig`)::

    x  (B, N, 3) = [p_i - c_i(r), m_i(r)]           node features (the env's observations)
    z0 = x * [offset_scale, offset_scale, mass_scale]   fixed input scaling (see `GNNConfig`)
    z_l = σ( Σ_{k=0..K} S^k z_{l-1} H_{l,k} + b_l ),  l = 1..L     graph convolutions
    u_i = MLP(z_{L,i}) : width -> mlp_hidden -> 2    per-node decoder (σ between the two layers)

with the graph shift operator S_ij = C ||p_i - p_j|| on Voronoi (Delaunay) edges and 0 elsewhere
(`shift_operator`). H_{1,k} is 3 x width, H_{l,k} (l > 1) is width x width. S^k z is computed by
k repeated products S (S (... z)); S^k itself is never formed. An order-K filter mixes in the
K-hop neighbourhood, so a node's output depends on its K·L-hop neighbourhood only; K = 0 is a
per-robot network (no communication). `communication=False` (constructor, `forward(...,
communication=False)` or `GNNPolicy.set_communication(False)`) sets S = 0: the paper's
communication ablation, which a K > 0 model can be evaluated under.

Beyond the paper, ``GNNConfig(area_offsets=True)`` appends p_i - g_i to the input, x (B, N, 5) =
[p - c, m, p - g], g_i the centroid by area of V_i ∩ A_i(r) (`coverage_env.sim.area_offsets`):
g - p points to the robot's free space (away from its neighbours and the walls), which [p - c, m]
cannot tell wherever the robot senses no density (there c = p and m = 0).

`GNNPolicy` computes its actions in float64 with every product taken graph by graph
(``CoverageGNN.forward(..., per_graph=True)``), on a float64 copy of the weights it keeps. A
robot's action then depends on its own graph's state only: not on how many graphs are batched with
it (`act_batch` over 1 or 100 environments), nor on torch's thread count, and the PettingZoo path
(`act`) and the batched path (`act_batch`) give bit-identical actions for the same state. Training
(`imitation.train`) uses the default float32 forward, whose fused products over the flattened
batch are faster.

Public API
==========
=============================================  ====================================================
`GNNConfig`                                    architecture hyperparameters; `to_dict`/`from_dict`
`CoverageGNN(config=None, communication=True)` the torch module; `forward(x, S, communication=None,
                                               per_graph=False)`
`shift_operator(adjacency, positions, C)`      S from the whole graph (B, N, N) (centralized view)
`shift_operator_from_neighbours(...)`          S built row by row from each robot's own neighbour
                                               list and displacements (decentralized view)
`GNNPolicy(model, communication=True)`         the policy protocol: `reset(env)`, `act(obs, infos)`,
                                               `reset_batch(sim)`, `act_batch(sim)` or
                                               `act_batch(features, adjacency, positions)`,
                                               `set_communication(flag)`,
                                               `from_checkpoint(path)`, `pretrained(name)`
`save_checkpoint(path, model, metadata)`       one ``.pt`` file (see below)
`load_checkpoint(path, expected_config=None)`  -> (model, metadata); `ValueError` on any mismatch
`available_checkpoints(directory=None)`        names of the shipped checkpoints
`CHECKPOINT_DIR`                               where `pretrained` looks (``policies/checkpoints``)
=============================================  ====================================================

Checkpoint format
=================
A checkpoint is a single ``.pt`` file written by `torch.save` holding a plain dict::

    {"state_dict": {name: tensor, ...}, "metadata_json": "<JSON string>"}

so it loads with ``torch.load(path, weights_only=True)`` (tensors and a string only). The JSON
metadata always has ``"format"`` (`CHECKPOINT_FORMAT`), ``"architecture"`` (`GNNConfig.to_dict`),
``"coverage_env_version"`` and ``"torch_version"``, plus whatever the caller passes (by convention
``"env_config"`` — a `CoverageConfig` is stored via its ``to_json`` — and data/training summaries).
`save_checkpoint` also writes a human-readable copy of the metadata next to it (``<stem>.json``);
that sidecar is informational only, `load_checkpoint` reads the ``.pt`` alone.

The metadata also holds ``"weights_sha256"``: a sha256 over every tensor's name, dtype, shape and
bytes, in sorted name order. `save_checkpoint` refuses a model with NaN or inf weights;
`load_checkpoint` refuses (`ValueError`, naming the file) a file torch cannot read, metadata that
is not a JSON object with the keys above of the right types, weights that do not match the
checksum (a corrupted file) and non-finite weights. A checkpoint without a checksum is refused
too; to re-save one, load ``blob = torch.load(path, weights_only=True)``, put
``blob["state_dict"]`` into a ``CoverageGNN(GNNConfig.from_dict(metadata["architecture"]))`` and
`save_checkpoint` it with the metadata minus `RESERVED_METADATA`.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coverage_env.config import is_int, is_real
from coverage_env.extras import require
from coverage_env.files import atomic_write, jsonable
from policies.base import features_of, limit_speed

torch = require("torch")
nn = torch.nn

__all__ = [
    "ACTIVATIONS",
    "CHECKPOINT_DIR",
    "CHECKPOINT_FORMAT",
    "CoverageGNN",
    "GNNConfig",
    "GNNPolicy",
    "GraphFilter",
    "RESERVED_METADATA",
    "available_checkpoints",
    "load_checkpoint",
    "save_checkpoint",
    "shift_operator",
    "shift_operator_from_neighbours",
]

#: Directory `GNNPolicy.pretrained(name)` reads ``{name}.pt`` from (monkeypatch it in tests).
CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"

#: Version tag of the checkpoint layout written by `save_checkpoint`.
CHECKPOINT_FORMAT = "coverage_env.gnn/1"

#: Metadata keys `save_checkpoint` writes itself (a caller's metadata must not hold them).
RESERVED_METADATA = frozenset({"format", "architecture", "coverage_env_version", "torch_version", "weights_sha256"})

#: Pointwise nonlinearities σ selectable by name.
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "leaky_relu": nn.LeakyReLU}

N_FEATURES = 3  # the paper's input [p - c (2), m (1)]
N_ACTIONS = 2


# --------------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class GNNConfig:
    """Architecture hyperparameters of `CoverageGNN`; invalid values raise `ValueError`.

    The defaults are the paper's (L = 2, λ = 64, decoder 64 -> 32 -> 2, ReLU, K = 2) plus the two
    choices the paper leaves open: the edge-weight constant C and a fixed input scaling.
    """

    k_hops: int = 2
    """Order K of every graph filter (the paper compares K = 0, 1, 2); K = 0 uses no communication."""

    layers: int = 2
    """Number L of graph-convolution layers."""

    width: int = 64
    """Latent size λ: H_{1,k} is `n_features` x λ, H_{l,k} is λ x λ for l > 1."""

    mlp_hidden: int = 32
    """Hidden size of the per-node two-layer decoder MLP λ -> mlp_hidden -> 2."""

    activation: str = "relu"
    """Pointwise nonlinearity σ after every graph convolution and inside the decoder:
    "relu", "tanh" or "leaky_relu" (negative slope 0.01)."""

    edge_scale: float = 0.1
    """Edge-weight constant C in S_ij = C ||p_i - p_j||. The paper only says "a suitably chosen
    normalization constant"; the env's graph uses sqrt(N / area) (0.5 for the paper config), but with
    that C the entries of S² grow large and training spiked in a prototype, while C = 0.1 trained
    stably. The model always uses this C, whatever `CoverageConfig.edge_scale` says."""

    offset_scale: float = 0.5
    """Fixed factor applied to the offset features p - c before the first layer. Default 1 / r for
    the paper's sensing radius r = 2, so that |p - c| of a robot whose cell ∩ disk is non-empty is
    at most about 1 (the centroid lies inside the disk)."""

    mass_scale: float = 10.0
    """Fixed factor applied to the mass feature m before the first layer. Default N = 10 for the
    paper config: the masses sum to at most ∫φ = 1, so m·N is about 1 for an even share."""

    area_offsets: bool = False
    """Beyond the paper: also feed each robot p - g (see the module doc), scaled by `offset_scale`.
    A robot that senses nothing then still knows which way its free space lies, which is what it
    needs to explore. False is the paper's input [p - c, m]."""

    @property
    def n_features(self) -> int:
        """Node input size: 3 ([p - c, m]), or 5 with `area_offsets`."""
        return N_FEATURES + 2 * self.area_offsets

    def __post_init__(self) -> None:
        for name in ("k_hops", "layers", "width", "mlp_hidden"):
            value = getattr(self, name)
            if not is_int(value):
                raise ValueError(f"GNNConfig.{name}={value!r}: must be an integer")
            object.__setattr__(self, name, int(value))
        if self.k_hops < 0:
            raise ValueError(f"GNNConfig.k_hops={self.k_hops}: must be >= 0 (the paper uses 0, 1 or 2)")
        for name in ("layers", "width", "mlp_hidden"):
            if getattr(self, name) < 1:
                raise ValueError(f"GNNConfig.{name}={getattr(self, name)}: must be >= 1")
        if not isinstance(self.area_offsets, (bool, np.bool_)):
            raise ValueError(f"GNNConfig.area_offsets={self.area_offsets!r}: must be True or False")
        object.__setattr__(self, "area_offsets", bool(self.area_offsets))
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"GNNConfig.activation={self.activation!r}: must be one of {sorted(ACTIVATIONS)}")
        for name in ("edge_scale", "offset_scale", "mass_scale"):
            value = getattr(self, name)
            if not is_real(value):
                raise ValueError(f"GNNConfig.{name}={value!r}: must be a number")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"GNNConfig.{name}={value!r}: must be finite and > 0")
            object.__setattr__(self, name, float(value))

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-friendly dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "GNNConfig":
        """Inverse of `to_dict`; an unknown key raises `ValueError`."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown GNNConfig field(s) {unknown}; known fields: {sorted(known)}")
        return cls(**data)

    def replace(self, **changes: Any) -> "GNNConfig":
        """A copy with some fields changed (validated)."""
        return type(self).from_dict({**self.to_dict(), **changes})


# ------------------------------------------------------------------------------ shift operator
def shift_operator(
    adjacency: np.ndarray | torch.Tensor,
    positions: np.ndarray | torch.Tensor,
    edge_scale: float,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Graph shift operator S_ij = C ||p_i - p_j|| where adjacency[i, j], else exactly 0.

    Args:
        adjacency: (B, N, N) or (N, N) bool (Voronoi/Delaunay neighbours, e.g. `sim.moments.adjacency`).
        positions: (B, N, 2) or (N, 2) robot positions.
        edge_scale: the constant C.
        dtype: dtype of the result.

    Returns:
        S with the leading shape of `adjacency`, as a torch tensor (on `positions`' device if a tensor).
    """
    adjacency = torch.as_tensor(adjacency, dtype=torch.bool)
    positions = torch.as_tensor(positions).to(torch.float64)
    adjacency = adjacency.to(positions.device)
    if adjacency.shape[-1] != adjacency.shape[-2] or adjacency.shape[:-1] != positions.shape[:-1] or positions.shape[-1] != 2:
        raise ValueError(f"shift_operator: adjacency {tuple(adjacency.shape)} and positions {tuple(positions.shape)} disagree")
    offsets = positions.unsqueeze(-3) - positions.unsqueeze(-2)  # [..., i, j] = p_j - p_i
    distances = torch.linalg.vector_norm(offsets, dim=-1)
    weights = edge_scale * distances
    return torch.where(adjacency, weights, torch.zeros_like(weights)).to(dtype)


def shift_operator_from_neighbours(
    neighbours: Sequence[Sequence[int]],
    displacements: Sequence[np.ndarray],
    edge_scale: float,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """S (N, N) assembled row by row from what each robot knows about itself (decentralized view).

    Row i uses only robot i's neighbour indices `neighbours[i]` and its measured relative
    displacements `displacements[i]` ((deg_i, 2), p_j - p_i): S_ij = C ||p_j - p_i||.
    """
    n = len(neighbours)
    if len(displacements) != n:
        raise ValueError(f"{n} neighbour lists but {len(displacements)} displacement arrays")
    shift = np.zeros((n, n), dtype=np.float64)
    for i, (idx, disp) in enumerate(zip(neighbours, displacements)):
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        disp = np.asarray(disp, dtype=np.float64).reshape(-1, 2)
        if len(idx) != len(disp):
            raise ValueError(f"robot {i}: {len(idx)} neighbours but {len(disp)} displacements")
        if len(idx) and (idx.min() < 0 or idx.max() >= n):
            raise ValueError(f"robot {i}: neighbour index out of range 0..{n - 1}: {idx.tolist()}")
        shift[i, idx] = edge_scale * np.linalg.norm(disp, axis=-1)
    return torch.as_tensor(shift, dtype=dtype)


# ---------------------------------------------------------------------------------------- model
class GraphFilter(nn.Module):
    """One graph convolution Σ_{k=0..K} S^k z H_k + b (no nonlinearity).

    Parameters: ``weight`` (K+1, in, out) holding the matrix taps H_k, and ``bias`` (out,).
    """

    def __init__(self, in_features: int, out_features: int, k_hops: int) -> None:
        super().__init__()
        self.in_features, self.out_features, self.k_hops = in_features, out_features, k_hops
        self.weight = nn.Parameter(torch.empty(k_hops + 1, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Same law as nn.Linear on the concatenation [z, Sz, ..., S^K z].
        bound = 1.0 / math.sqrt((self.k_hops + 1) * self.in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, z: torch.Tensor, shift: torch.Tensor | None, per_graph: bool = False) -> torch.Tensor:
        """z (B, N, in), shift (B, N, N) or None (= no edges) -> (B, N, out); `per_graph` as for
        `_affine`."""
        if shift is None:  # S = 0: every higher-order term vanishes
            return _affine(z, self.weight[0], self.bias, per_graph)
        terms = [z]
        for _ in range(self.k_hops):
            terms.append(torch.bmm(shift, terms[-1]))  # S^k z by repeated products, graph by graph
        # [z, Sz, ..., S^K z] @ [H_0; H_1; ...; H_K]: one matrix product for all taps.
        stacked = torch.cat(terms, dim=-1)
        return _affine(stacked, self.weight.reshape(-1, self.out_features), self.bias, per_graph)

    def extra_repr(self) -> str:
        return f"in={self.in_features}, out={self.out_features}, K={self.k_hops}"


def _affine(z: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, per_graph: bool = False) -> torch.Tensor:
    """z (B, N, in) @ weight (in, out) + bias over the last axis.

    By default one fused matrix product on the flattened B·N rows: on a CPU a third faster than the
    batched product followed by the addition (the second layer of a 1024-graph batch: 1.3 against
    2.0 ms), about 5 % of a training step. Its rounding may depend on B (the BLAS picks its kernel
    by the number of rows). With `per_graph`, B products of one graph's N rows each (`torch.bmm`)
    and then the addition: every graph is computed with the same shapes whatever B is.
    """
    if per_graph:
        return torch.bmm(z, weight.expand(z.shape[0], *weight.shape)) + bias
    flat = torch.addmm(bias, z.reshape(-1, z.shape[-1]), weight)
    return flat.reshape(*z.shape[:-1], weight.shape[-1])


class CoverageGNN(nn.Module):
    """The paper's GNN: L graph-convolution layers then a per-node MLP decoder (see module doc).

    Args:
        config: a `GNNConfig` (defaults to the paper's architecture).
        communication: False removes every edge (S = 0) in every forward pass: the communication
            ablation. `forward(..., communication=...)` overrides it for one call.

    `forward(x, shift)`: x (B, N, F) raw features [p - c, m], F = ``config.n_features`` (and p - g
    with ``config.area_offsets``; the scaling of `config` is applied inside), shift (B, N, N) from
    `shift_operator` with C = ``config.edge_scale``; unbatched (N, F) and (N, N) inputs give (N, 2). Returns the actions (B, N, 2), unclipped (the env clips them to
    ``max_speed``). ``per_graph=True`` takes every product graph by graph (see `_affine`), so that
    a graph's outputs do not depend on B; in float64 they are then also independent of torch's
    thread count (what `GNNPolicy` uses); the default fused products are faster for training.
    """

    def __init__(self, config: GNNConfig | None = None, communication: bool = True) -> None:
        super().__init__()
        self.config = config if config is not None else GNNConfig()
        if not isinstance(self.config, GNNConfig):
            raise ValueError(f"config must be a GNNConfig, got {type(self.config).__name__}")
        self.communication = bool(communication)
        cfg = self.config
        sizes = [cfg.n_features] + [cfg.width] * cfg.layers
        self.filters = nn.ModuleList(GraphFilter(a, b, cfg.k_hops) for a, b in zip(sizes[:-1], sizes[1:]))
        self.sigma = ACTIVATIONS[cfg.activation]()
        self.decoder = nn.Sequential(
            nn.Linear(cfg.width, cfg.mlp_hidden), ACTIVATIONS[cfg.activation](), nn.Linear(cfg.mlp_hidden, N_ACTIONS)
        )
        scale = torch.tensor([cfg.offset_scale, cfg.offset_scale, cfg.mass_scale] + [cfg.offset_scale] * 2 * cfg.area_offsets)
        self.register_buffer("feature_scale", scale, persistent=False)

    def forward(
        self, x: torch.Tensor, shift: torch.Tensor, communication: bool | None = None, per_graph: bool = False
    ) -> torch.Tensor:
        unbatched = x.dim() == 2
        if unbatched:
            x, shift = x.unsqueeze(0), shift.unsqueeze(0)
        n_features = self.config.n_features
        if x.dim() != 3 or x.shape[-1] != n_features:
            raise ValueError(f"x must be (B, N, {n_features}), got {tuple(x.shape)}")
        if shift.shape != (*x.shape[:2], x.shape[1]):
            raise ValueError(f"shift must be (B, N, N) = {(*x.shape[:2], x.shape[1])}, got {tuple(shift.shape)}")
        communicate = self.communication if communication is None else bool(communication)
        shift = shift.to(x.dtype) if communicate else None
        z = x * self.feature_scale.to(x.dtype)
        for graph_filter in self.filters:
            z = self.sigma(graph_filter(z, shift, per_graph))
        if per_graph:
            hidden, sigma, output = self.decoder
            out = _affine(sigma(_affine(z, hidden.weight.T, hidden.bias, True)), output.weight.T, output.bias, True)
        else:
            out = self.decoder(z)
        return out.squeeze(0) if unbatched else out

    def shift_operator(self, adjacency: Any, positions: Any) -> torch.Tensor:
        """`shift_operator` with this model's C, on this model's device and dtype."""
        param = next(self.parameters())
        return shift_operator(adjacency, positions, self.config.edge_scale).to(param.device, param.dtype)

    def extra_repr(self) -> str:
        return f"communication={self.communication}"


# ---------------------------------------------------------------------------------------- policy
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
      (the protocol's form) reads ``sim.features()``, ``sim.moments.adjacency`` and
      ``sim.positions``. `reset_batch(sim)` stores ``sim.config.max_speed``.
    * A model with ``config.area_offsets`` also reads each robot's p - g: from
      ``env.area_offsets()`` in `act` (the env given to `reset`), from ``sim.area_offsets()`` in
      `act_batch(sim)`.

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

    The network runs in float64, graph by graph (``per_graph=True``), on a float64 copy of the
    model's weights that the policy makes at its first action and remakes whenever a parameter of
    `model` has changed since (e.g. a training step): a state gets the same actions in `act` and
    `act_batch`, whatever the batch size and torch's thread count (see the module doc).
    """

    def __init__(self, model: CoverageGNN, communication: bool | None = True, action_gain: float = 1.0) -> None:
        if not isinstance(model, CoverageGNN):
            raise ValueError(f"model must be a CoverageGNN, got {type(model).__name__}")
        if not (is_real(action_gain) and math.isfinite(action_gain) and action_gain > 0):
            raise ValueError(f"action_gain={action_gain!r}: must be a finite number > 0")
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
        model, metadata = load_checkpoint(path, expected_config=expected_config, map_location=map_location)
        gain = metadata.get("action_gain", 1.0) if action_gain is None else action_gain
        policy = cls(model, communication=communication, action_gain=gain)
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
        directory = Path(CHECKPOINT_DIR if directory is None else directory)
        available = available_checkpoints(directory)
        if name not in available:
            listing = ", ".join(repr(a) for a in available) if available else "none (no checkpoints installed)"
            raise ValueError(f"unknown pretrained GNN {name!r} in {directory}; available: {listing}")
        return cls.from_checkpoint(directory / f"{name}.pt", communication=communication, expected_config=expected_config,
                                   action_gain=action_gain)

    # -- protocol
    def set_communication(self, enabled: bool) -> None:
        """Enable or ablate (S = 0) inter-robot communication for subsequent actions."""
        self.communication = bool(enabled)

    def reset(self, env: Any) -> None:
        """Remember `env`'s agent order and the robots' speed limit; nothing privileged is read.
        A model with area offsets also keeps `env`, to ask it for them at every step."""
        self.agents = list(env.possible_agents)
        self.max_speed = _max_speed_of(env)
        self._env = env if self.model.config.area_offsets else None

    def reset_batch(self, sim: Any) -> None:
        """Remember the speed limit of the robots of `sim` (a `CoverageSim`)."""
        self.max_speed = float(sim.config.max_speed)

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
        shift = shift_operator_from_neighbours(neighbours, displacements, self.model.config.edge_scale, torch.float64)
        actions = self._run(features[None], shift[None])[0]
        return {agent: actions[index[agent]].copy() for agent in agents}

    def act_batch(self, features: Any, adjacency: Any = None, positions: Any = None) -> np.ndarray:
        """Batched actions: features (B, N, F), F = ``model.config.n_features``, adjacency (B, N, N),
        positions (B, N, 2) -> (B, N, 2) float32 (unbatched (N, ...) inputs give (N, 2)); or
        `act_batch(sim)` for a `CoverageSim`."""
        if adjacency is None and positions is None and hasattr(features, "moments"):
            sim = features
            features, adjacency, positions = sim.features(), sim.moments.adjacency, sim.positions
            if self.model.config.area_offsets:
                features = np.concatenate([features, sim.area_offsets()], axis=-1)
        if adjacency is None or positions is None:
            raise ValueError("act_batch needs (features, adjacency, positions), or a CoverageSim alone")
        features = torch.as_tensor(features)
        unbatched = features.dim() == 2
        shift = shift_operator(adjacency, positions, self.model.config.edge_scale, torch.float64)
        if unbatched:
            features, shift = features[None], shift[None]
        actions = self._run(features, shift)
        return actions[0] if unbatched else actions

    def _run(self, features: Any, shift: torch.Tensor) -> np.ndarray:
        """Speed-limited actions (B, N, 2) for features (B, N, F) and float64 S (B, N, N)."""
        model = self._float64_model()
        device = next(model.parameters()).device
        x = torch.as_tensor(features).to(device, torch.float64)
        with torch.no_grad():
            out = model(x, shift.to(device, torch.float64), communication=self.communication, per_graph=True)
        out = out.cpu().numpy() * self.action_gain
        return limit_speed(out, self.max_speed)

    def _float64_model(self) -> CoverageGNN:
        """The float64 copy of `model`, remade when a parameter was replaced or changed in place
        (its storage or its version counter differs)."""
        identity = tuple((p.data_ptr(), p._version, p.device) for p in self.model.parameters())
        if self._float64 is None or self._float64[0] != identity:
            self._float64 = identity, copy.deepcopy(self.model).to(torch.float64).requires_grad_(False)
        return self._float64[1]


def _max_speed_of(env: Any) -> float:
    """The robots' speed limit: ``env.config.max_speed`` (through wrappers), else inf."""
    for candidate in (env, getattr(env, "unwrapped", None)):
        config = getattr(candidate, "config", None)
        if config is not None and hasattr(config, "max_speed"):
            return float(config.max_speed)
    return math.inf


# ----------------------------------------------------------------------------------- checkpoints
#: Metadata key of the weights' checksum (`_weights_sha256`), one of `RESERVED_METADATA`.
_CHECKSUM_KEY = "weights_sha256"
#: Metadata keys every checkpoint holds, with their JSON types.
_METADATA_TYPES = {"architecture": dict, "coverage_env_version": str, "torch_version": str, _CHECKSUM_KEY: str}


def _weights_sha256(state: Mapping[str, torch.Tensor]) -> str:
    """Hex sha256 over every tensor's name, dtype, shape and bytes, in sorted name order."""
    import hashlib

    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        digest.update(json.dumps([name, str(tensor.dtype), list(tensor.shape)]).encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def _nonfinite_weights(state: Mapping[str, torch.Tensor]) -> list[str]:
    """``"name (count)"`` for every floating-point tensor of `state` that holds NaN or inf values."""
    counts = {name: int((~torch.isfinite(t)).sum()) for name, t in state.items() if t.is_floating_point()}
    return [f"{name} ({count} values)" for name, count in sorted(counts.items()) if count]


def save_checkpoint(
    path: str | Path, model: CoverageGNN, metadata: Mapping[str, Any] | None = None, sidecar: bool = True
) -> Path:
    """Write `model`'s weights and metadata to the single file `path` (see module doc).

    `metadata` is any JSON-friendly mapping (a `CoverageConfig` value is stored via ``to_json``);
    by convention ``"env_config"`` holds the env config the model was trained for, which
    `load_checkpoint(expected_config=...)` checks. The keys of `RESERVED_METADATA` (format,
    architecture, versions, weights checksum) are written by this function. A model with NaN or
    inf weights raises `ValueError`. With `sidecar`, a readable copy of the metadata goes to
    ``<path stem>.json`` (never read back). Both files are written atomically (`atomic_write`):
    a killed writer leaves the previous files or none, never a part of one.
    """
    import coverage_env

    if not isinstance(model, CoverageGNN):
        raise ValueError(f"model must be a CoverageGNN, got {type(model).__name__}")
    clash = sorted(RESERVED_METADATA & set(metadata or {}))
    if clash:
        raise ValueError(f"metadata keys {clash} are reserved (written by save_checkpoint)")
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    nonfinite = _nonfinite_weights(state)
    if nonfinite:
        raise ValueError(f"refusing to save a model with non-finite weights: {', '.join(nonfinite)}")
    meta = {
        "format": CHECKPOINT_FORMAT,
        "architecture": model.config.to_dict(),
        "coverage_env_version": coverage_env.__version__,
        "torch_version": torch.__version__,
        _CHECKSUM_KEY: _weights_sha256(state),
        **jsonable(dict(metadata or {})),
    }
    text = json.dumps(meta, indent=2, sort_keys=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        torch.save({"state_dict": state, "metadata_json": text}, handle)
    if sidecar:
        with atomic_write(path.with_suffix(".json")) as handle:
            handle.write((text + "\n").encode())
    return path


def _config_mismatches(expected: Mapping[str, Any], stored: Mapping[str, Any]) -> list[str]:
    problems = []
    for key, want in expected.items():
        if key not in stored:
            problems.append(f"{key}: expected {want!r}, not recorded in the checkpoint")
            continue
        have = stored[key]
        same = have == want
        if not same and isinstance(have, (int, float)) and isinstance(want, (int, float)):
            same = math.isclose(have, want, rel_tol=1e-9, abs_tol=1e-12)
        if not same:
            problems.append(f"{key}: checkpoint has {have!r}, expected {want!r}")
    return problems


def _read_metadata(path: Path, text: Any) -> dict[str, Any]:
    """The metadata dict of the checkpoint `path` from its ``metadata_json``; `ValueError` unless it
    is a JSON object of this `CHECKPOINT_FORMAT` with every key `save_checkpoint` writes."""
    if not isinstance(text, str):
        raise ValueError(f"{path}: 'metadata_json' must be a string, got {type(text).__name__}")
    try:
        metadata = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: 'metadata_json' is not valid JSON: {error}") from error
    if not isinstance(metadata, dict):
        raise ValueError(f"{path}: the metadata must be a JSON object, got {type(metadata).__name__}")
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: unsupported checkpoint format {metadata.get('format')!r}; expected {CHECKPOINT_FORMAT!r}")
    if _CHECKSUM_KEY not in metadata:
        raise ValueError(f"{path}: the metadata has no weights checksum ({_CHECKSUM_KEY!r}); re-save the checkpoint "
                         "as the policies.gnn docstring ('Checkpoint format') describes")
    types = {**_METADATA_TYPES, **({"env_config": dict} if "env_config" in metadata else {})}
    problems = [f"{key!r} missing" for key in types if key not in metadata]
    problems += [f"{key!r} is a {type(metadata[key]).__name__}, expected a {kind.__name__}"
                 for key, kind in types.items() if key in metadata and not isinstance(metadata[key], kind)]
    if problems:
        raise ValueError(f"{path}: invalid metadata: " + "; ".join(problems))
    return metadata


def load_checkpoint(
    path: str | Path, expected_config: Any = None, map_location: Any = "cpu"
) -> tuple[CoverageGNN, dict[str, Any]]:
    """Load a checkpoint of `save_checkpoint` -> (model in eval mode, metadata dict).

    Uses ``torch.load(path, weights_only=True)``. Raises `ValueError` naming `path` when the file
    is not such a checkpoint (unreadable, or its metadata is not a JSON object with the keys and
    types `save_checkpoint` writes), when its weights do not match the stored checksum or hold NaN
    or inf, when its state_dict does not match the stored `GNNConfig` (missing/unexpected keys or
    wrong shapes), or when `expected_config` (a `CoverageConfig` or a mapping of its fields; only
    the fields given are compared) disagrees with the stored ``"env_config"``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # noqa: BLE001 - re-raised with context
        raise ValueError(f"{path} is not a loadable GNN checkpoint: {error}") from error
    if not isinstance(blob, dict) or "state_dict" not in blob or "metadata_json" not in blob:
        raise ValueError(f"{path} is not a GNN checkpoint (expected keys 'state_dict' and 'metadata_json')")
    metadata = _read_metadata(path, blob["metadata_json"])
    state = blob["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) and torch.is_tensor(v) for k, v in state.items()):
        raise ValueError(f"{path}: 'state_dict' must map parameter names to tensors")
    if _weights_sha256(state) != metadata[_CHECKSUM_KEY]:
        raise ValueError(f"{path}: the weights do not match the checksum in the metadata ({_CHECKSUM_KEY!r}): "
                         "the file is corrupted or was modified outside save_checkpoint")
    nonfinite = _nonfinite_weights(state)
    if nonfinite:
        raise ValueError(f"{path}: non-finite weights: {', '.join(nonfinite)}")
    try:
        config = GNNConfig.from_dict(metadata["architecture"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: invalid 'architecture' in the metadata: {error}") from error
    model = CoverageGNN(config)
    reference = model.state_dict()
    problems = [f"missing {k} {tuple(v.shape)}" for k, v in reference.items() if k not in state]
    problems += [f"unexpected {k} {tuple(v.shape)}" for k, v in state.items() if k not in reference]
    problems += [
        f"{k}: shape {tuple(state[k].shape)} in the file, {tuple(v.shape)} for the stored architecture"
        for k, v in reference.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    if problems:
        raise ValueError(f"{path}: state_dict does not match the stored architecture {config}: " + "; ".join(problems))
    model.load_state_dict(state)
    model.eval()
    if expected_config is not None:
        if "env_config" not in metadata:
            raise ValueError(f"{path}: an env config was expected but the checkpoint records none ('env_config')")
        expected = jsonable(expected_config)
        if not isinstance(expected, Mapping):
            raise ValueError(f"expected_config must be a CoverageConfig or a mapping, got {type(expected_config).__name__}")
        problems = _config_mismatches(expected, metadata["env_config"])
        if problems:
            raise ValueError(f"{path}: env config mismatch: " + "; ".join(problems))
    return model, metadata


def available_checkpoints(directory: str | Path | None = None) -> list[str]:
    """Sorted names (file stems) of the ``.pt`` checkpoints in `directory` (default `CHECKPOINT_DIR`)."""
    directory = Path(CHECKPOINT_DIR if directory is None else directory)
    if not directory.is_dir():
        return []
    return sorted(p.stem for p in directory.glob("*.pt"))
