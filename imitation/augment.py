"""The eight symmetries of the square, applied to training samples (``TrainConfig.augment``).

Mirroring or rotating a coverage state by a symmetry of the square gives another state, and the
expert's action there is the image of its action here. A symmetry g of the dihedral group D4 is
a `Symmetry`: an optional swap of x and y, then optional sign flips of x and of y. It acts on

* vectors, by that signed permutation: the offsets p - c (features 0, 1), the area offsets p - g
  (features 3, 4, where present), the labels, and the values of the map channels that hold x and y
  components (`coverage_env.sim.MAP_VECTOR_CHANNELS`: the neighbours' Δx / R, Δy / R);
* the map grids (…, S, S), indexed [x, y] (`CoverageSim.map_observations`), by the same
  transpose and reversals of the two grid axes;
* not at all on the mass m, the scalar map channels' values, or the shift operator S (its weights
  are distances).

A world is mapped onto a world of the same kind when the task is invariant under g: square
worlds under all eight, rectangles under the four without a swap (`symmetries`), any world under
those its domain and fixed density, if any, have (`world_symmetries`, which asks
`coverage_env.domain.Domain.has_symmetry`; training refuses an augmentation beyond them). The
sensing and the map windows snap to the nearest grid point, so a transformed state's maps equal
the transformed maps exactly; its features and the expert's actions do so for the mirror images,
and for a swap of x and y up to the cell moments' discretization (the kernel integrates raster
rows, along x, exactly in y): within about 1 % (`tests/imitation/test_augment.py` checks both on
transformed worlds).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch

from coverage_env.config import CoverageConfig
from coverage_env.domain import Domain
from coverage_env.sim import MAP_VECTOR_CHANNELS


@dataclass(frozen=True)
class Symmetry:
    """x, y -> (y, x) if `swap`, then x -> -x if `flip_x` and y -> -y if `flip_y`."""

    swap: bool
    flip_x: bool
    flip_y: bool

    def __str__(self) -> str:
        """The map as a formula, e.g. ``(x, y) -> (-y, x)``."""
        first, second = ("y", "x") if self.swap else ("x", "y")
        return f"(x, y) -> ({'-' * self.flip_x}{first}, {'-' * self.flip_y}{second})"

    def vectors(self, values: torch.Tensor) -> torch.Tensor:
        """Apply to the last axis (…, 2) of `values`."""
        if self.swap:
            values = values.flip(-1)
        signs = torch.tensor([-1.0 if self.flip_x else 1.0, -1.0 if self.flip_y else 1.0], dtype=values.dtype,
                             device=values.device)
        return values * signs

    def features(self, features: torch.Tensor) -> torch.Tensor:
        """Apply to node features (…, F): [p - c, m] or [p - c, m, p - g]."""
        out = features.clone()
        out[..., 0:2] = self.vectors(features[..., 0:2])
        if features.shape[-1] == 5:
            out[..., 3:5] = self.vectors(features[..., 3:5])
        return out

    def maps(self, maps: torch.Tensor) -> torch.Tensor:
        """Apply to map observations (…, C, S, S): the grids, then the vector channels' values."""
        if self.swap:
            maps = maps.transpose(-1, -2)
        flips = [axis for axis, flip in ((-2, self.flip_x), (-1, self.flip_y)) if flip]
        if flips:
            maps = maps.flip(flips)
        vector = list(MAP_VECTOR_CHANNELS)
        out = maps if flips else maps.clone()  # flip() made a new tensor; a transpose alone is a view
        out[..., vector, :, :] = self.vectors(maps[..., vector, :, :].movedim(-3, -1)).movedim(-1, -3)
        return out


def symmetries(square: bool = True) -> list[Symmetry]:
    """The symmetries of a square world (8, the identity first), or of a rectangle (the 4 without
    a swap)."""
    return [Symmetry(swap, fx, fy) for swap, fx, fy in itertools.product((False, True), repeat=3)
            if square or not swap]


def world_symmetries(config: CoverageConfig) -> list[Symmetry]:
    """The symmetries of the square that map the task of `config` onto itself: those its domain
    has, on its fixed density raster too where it has one (`Domain.has_symmetry`). The random
    densities and starts are drawn uniformly over the domain and the sensors are disks or
    axis-aligned squares, so they add no condition."""
    domain = Domain.from_config(config)
    return [s for s in symmetries() if domain.has_symmetry(s.swap, s.flip_x, s.flip_y, config.density)]
