"""`GNNConfig`: the architecture hyperparameters of `CoverageGNN`."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from coverage_env.config import CoverageConfig, check_fields, is_int, is_real
from coverage_env.sim import MAP_CHANNELS
from coverage_env.extras import require

torch = require("torch")
nn = torch.nn


#: Pointwise nonlinearities σ selectable by name.
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "leaky_relu": nn.LeakyReLU}

N_FEATURES = 3  # the paper's input [p - c (2), m (1)]
N_ACTIONS = 2

#: Values of `GNNConfig.perception`.
PERCEPTIONS = ("none", "cnn")
_PERCEPTION_SIZES = ("map_channels", "map_size", "cnn_layers", "cnn_channels", "cnn_features")
#: The field values of `GNNConfig.coveragecontrol` (the others are the defaults).
COVERAGECONTROL = {"perception": "cnn", "k_hops": 3, "layers": 3, "shift_scale": 1 / 128, "offset_scale": 1 / 64,
                   "mass_scale": 32.0}
#: Former field names still read by `GNNConfig.from_dict` (the shipped checkpoints' metadata).
LEGACY_NAMES = {"edge_scale": "shift_scale"}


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

    shift_scale: float = 0.1
    """Constant C of the graph shift operator S_ij = C ||p_i - p_j||. The paper only says "a suitably
    chosen normalization constant". The model always uses this C; the env's own edge weights
    (`CoverageConfig.edge_scale`, `CoverageSim.edge_scale`: sqrt(N / area) by default) are for
    `graph()` only. Checkpoints written before the field had this name store it as
    ``"edge_scale"`` (`LEGACY_NAMES`)."""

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

    perception: str = "none"
    """Per-robot perception in front of the graph filters: "none" (the paper: the features alone)
    or "cnn": a `policies.gnn.perception.MapEncoder` over the robot's map observation
    (``obs_mode="maps"``, which needs ``CoverageConfig.memory``), whose `cnn_features` outputs are
    appended to the scaled features as the first layer's input. The five fields below apply to
    "cnn" only."""

    map_channels: int = MAP_CHANNELS
    """Channels C of the map observation; must be `coverage_env.sim.MAP_CHANNELS`, what the env gives."""

    map_size: int = next(f.default for f in dataclasses.fields(CoverageConfig) if f.name == "obs_map_size")
    """Side S of the map observation; the default is ``CoverageConfig.obs_map_size``'s, and
    `GNNPolicy` refuses an env whose ``obs_map_size`` differs."""

    cnn_layers: int = 3
    """Stride-2 convolutions of the encoder (each halves the side)."""

    cnn_channels: int = 16
    """Channels of the first convolution; the later ones have twice as many."""

    cnn_features: int = 32
    """Outputs of the encoder per robot, appended to the features."""

    @property
    def n_features(self) -> int:
        """Feature size of a node (before perception): 3 ([p - c, m]), or 5 with `area_offsets`."""
        return N_FEATURES + 2 * self.area_offsets

    @property
    def takes_maps(self) -> bool:
        """Whether the model reads map observations (``perception="cnn"``)."""
        return self.perception == "cnn"

    @property
    def filter_inputs(self) -> int:
        """Input size of the first graph filter: the features plus the encoder's outputs."""
        return self.n_features + self.cnn_features * self.takes_maps

    def __post_init__(self) -> None:
        positive = (lambda v: is_int(v) and v >= 1, "must be an integer >= 1")
        scale = (lambda v: is_real(v) and math.isfinite(v) and v > 0, "must be a finite number > 0")
        check_fields(self, {
            "k_hops": (lambda v: is_int(v) and v >= 0, "must be an integer >= 0 (the paper uses 0, 1 or 2)"),
            **{name: positive for name in ("layers", "width", "mlp_hidden", *_PERCEPTION_SIZES)},
            "area_offsets": (lambda v: isinstance(v, (bool, np.bool_)), "must be True or False"),
            "perception": (lambda v: v in PERCEPTIONS, f"must be one of {PERCEPTIONS}"),
            "activation": (lambda v: v in ACTIVATIONS, f"must be one of {sorted(ACTIVATIONS)}"),
            "map_channels": (lambda v: v == MAP_CHANNELS,
                             f"the env's map observations have coverage_env.sim.MAP_CHANNELS = {MAP_CHANNELS} channels"),
            **{name: scale for name in ("shift_scale", "offset_scale", "mass_scale")},
        })
        for name in ("k_hops", "layers", "width", "mlp_hidden", *_PERCEPTION_SIZES):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("shift_scale", "offset_scale", "mass_scale"):
            object.__setattr__(self, name, float(getattr(self, name)))
        object.__setattr__(self, "area_offsets", bool(self.area_offsets))

    @classmethod
    def coveragecontrol(cls, **changes: Any) -> "GNNConfig":
        """The architecture for CoverageControl's task (`coverage_env.CoverageConfig.coveragecontrol`),
        that of the shipped ``coveragecontrol-lpac`` model: map perception (``"cnn"``), K = 3 hops
        (LPAC's), 3 layers, C = 1/128 (S_ij <= 1 within the communication range 128), offsets
        scaled by 1/64 (a quarter of the 256 local window) and masses by 32 (the team size: an even
        share of ∫φ = 1 is 1/32); `changes` override fields."""
        return cls(**{**COVERAGECONTROL, **changes})

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain JSON-friendly dict; without perception, the perception fields are
        left out (they do not apply), so such a config's dict is the paper architecture's alone."""
        data = dataclasses.asdict(self)
        if not self.takes_maps:
            for name in ("perception", *_PERCEPTION_SIZES):
                del data[name]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "GNNConfig":
        """Inverse of `to_dict`; a key of `LEGACY_NAMES` is read as its new name; an unknown key
        raises `ValueError`."""
        for old, new in LEGACY_NAMES.items():
            if old in data and new in data:
                raise ValueError(f"GNNConfig: both {old!r} and its new name {new!r} given")
        data = {LEGACY_NAMES.get(key, key): value for key, value in data.items()}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown GNNConfig field(s) {unknown}; known fields: {sorted(known)}")
        return cls(**data)

    def replace(self, **changes: Any) -> "GNNConfig":
        """A copy with some fields changed (validated). Every other field is kept, the perception
        sizes of a config without perception included (`to_dict` leaves those out)."""
        return type(self).from_dict({**dataclasses.asdict(self), **changes})
