"""`CoverageGNN`, the graph filters it stacks, and the graph shift operator S it filters with."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from coverage_env.extras import require
from policies.gnn.config import ACTIVATIONS, N_ACTIONS, GNNConfig
from policies.gnn.perception import MapEncoder

torch = require("torch")
nn = torch.nn


def shift_operator(
    adjacency: np.ndarray | torch.Tensor,
    positions: np.ndarray | torch.Tensor,
    shift_scale: float,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """Graph shift operator S_ij = C ||p_i - p_j|| where adjacency[i, j], else exactly 0.

    Args:
        adjacency: (B, N, N) or (N, N) bool (Voronoi/Delaunay neighbours, e.g. `sim.moments.adjacency`).
        positions: (B, N, 2) or (N, 2) robot positions.
        shift_scale: the constant C.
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
    weights = shift_scale * distances
    return torch.where(adjacency, weights, torch.zeros_like(weights)).to(dtype)


def shift_operator_from_neighbours(
    neighbours: Sequence[Sequence[int]],
    displacements: Sequence[np.ndarray],
    shift_scale: float,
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
        shift[i, idx] = shift_scale * np.linalg.norm(disp, axis=-1)
    return torch.as_tensor(shift, dtype=dtype)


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
    `shift_operator` with C = ``config.shift_scale``; unbatched (N, F) and (N, N) inputs give (N, 2).
    A model with ``config.perception="cnn"`` also takes ``maps`` (B, N, C, S, S), the robots' map
    observations, through its `MapEncoder` (``encoder``; None without perception). Returns the
    actions (B, N, 2), unclipped (the env clips them to ``max_speed``). ``per_graph=True`` takes
    every product graph by graph (see `_affine`), so that a graph's outputs do not depend on B; in
    float64 they are then also independent of torch's thread count (what `GNNPolicy` uses); the
    default fused products are faster for training.
    """

    def __init__(self, config: GNNConfig | None = None, communication: bool = True) -> None:
        super().__init__()
        self.config = config if config is not None else GNNConfig()
        if not isinstance(self.config, GNNConfig):
            raise ValueError(f"config must be a GNNConfig, got {type(self.config).__name__}")
        self.communication = bool(communication)
        cfg = self.config
        self.encoder = MapEncoder(cfg) if cfg.takes_maps else None
        sizes = [cfg.filter_inputs] + [cfg.width] * cfg.layers
        self.filters = nn.ModuleList(GraphFilter(a, b, cfg.k_hops) for a, b in zip(sizes[:-1], sizes[1:]))
        self.sigma = ACTIVATIONS[cfg.activation]()
        self.decoder = nn.Sequential(
            nn.Linear(cfg.width, cfg.mlp_hidden), ACTIVATIONS[cfg.activation](), nn.Linear(cfg.mlp_hidden, N_ACTIONS)
        )
        scale = torch.tensor([cfg.offset_scale, cfg.offset_scale, cfg.mass_scale] + [cfg.offset_scale] * 2 * cfg.area_offsets)
        self.register_buffer("feature_scale", scale, persistent=False)

    def forward(
        self, x: torch.Tensor, shift: torch.Tensor, communication: bool | None = None, per_graph: bool = False,
        maps: torch.Tensor | None = None,
    ) -> torch.Tensor:
        unbatched = x.dim() == 2
        if (maps is not None) != self.config.takes_maps:
            raise ValueError("this GNN takes maps (perception='cnn'): pass maps=" if maps is None
                             else "this GNN has no perception: it takes no maps")
        if unbatched:
            x, shift = x.unsqueeze(0), shift.unsqueeze(0)
            maps = None if maps is None else maps.unsqueeze(0)
        n_features = self.config.n_features
        if x.dim() != 3 or x.shape[-1] != n_features:
            raise ValueError(f"x must be (B, N, {n_features}), got {tuple(x.shape)}")
        if shift.shape != (*x.shape[:2], x.shape[1]):
            raise ValueError(f"shift must be (B, N, N) = {(*x.shape[:2], x.shape[1])}, got {tuple(shift.shape)}")
        communicate = self.communication if communication is None else bool(communication)
        shift = shift.to(x.dtype) if communicate else None
        z = x * self.feature_scale.to(x.dtype)
        if self.encoder is not None:
            if maps.shape[:2] != x.shape[:2]:
                raise ValueError(f"maps must be (B, N, ...) = {tuple(x.shape[:2])}, got {tuple(maps.shape)}")
            maps = maps.to(x.dtype)
            encoded = (torch.cat([self.encoder(maps[b : b + 1]) for b in range(len(maps))]) if per_graph
                       else self.encoder(maps))
            z = torch.cat([z, encoded], dim=-1)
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
        return shift_operator(adjacency, positions, self.config.shift_scale).to(param.device, param.dtype)

    def extra_repr(self) -> str:
        return f"communication={self.communication}"
