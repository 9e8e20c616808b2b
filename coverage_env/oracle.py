"""`Oracle`: the one documented door to privileged information about an episode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coverage_env.density import GaussianMixture
from coverage_env.domain import Domain
from coverage_env.geometry import CellMoments, cell_moments


@dataclass(frozen=True)
class Oracle:
    """Privileged information about one episode, for experts, evaluation and tests.

    Attributes:
        density: (nx, ny) φ on the raster, Σ φ h² = 1 (read-only).
        domain: the `Domain` (origin, resolution, mask, outline).
        mixture: the `GaussianMixture` that drew φ, or None for a user raster.
        tables: `density.table_shape(nx, ny)` row tables of φ for `coverage_env.geometry.cell_moments` (read-only).
    """

    density: np.ndarray
    domain: Domain
    mixture: GaussianMixture | None
    tables: np.ndarray

    def cell_moments(self, positions: np.ndarray, sensing_radius: float = np.inf) -> CellMoments:
        """Cell moments of configurations (B, N, 2) or (N, 2) on this episode's density."""
        return cell_moments(positions, self.tables[None], self.domain.origin, self.domain.resolution, sensing_radius)

    def coverage_reward(self, positions: np.ndarray) -> np.ndarray | float:
        """J(p) of configurations (B, N, 2) -> (B,), or of one (N, 2) -> float."""
        reward = self.cell_moments(positions).reward
        return float(reward) if np.ndim(reward) == 0 else reward
