"""`GNNConfig`: the architecture hyperparameters of `CoverageGNN`."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coverage_env.config import is_int, is_real
from coverage_env.extras import require

torch = require("torch")
nn = torch.nn


#: Pointwise nonlinearities σ selectable by name.
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "leaky_relu": nn.LeakyReLU}

N_FEATURES = 3  # the paper's input [p - c (2), m (1)]
N_ACTIONS = 2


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
