"""Helpers on the Voronoi-neighbour graphs of `cell_moments`: the communication range, compressed
rows and edge lists."""

from __future__ import annotations

import numba
import numpy as np


def limit_range(adjacency: np.ndarray, positions: np.ndarray, radius: float, envs: np.ndarray) -> None:
    """Remove, in place, the edges of the graphs ``adjacency[b]`` (N, N), b in `envs`, between
    robots of ``positions[b]`` (N, 2) at distance ``||p_i - p_j|| >= radius``."""
    _limit_range(adjacency, np.ascontiguousarray(positions, dtype=np.float64), float(radius),
                 np.asarray(envs, dtype=np.int64))


@numba.njit(cache=True)
def _limit_range(adjacency, positions, radius, envs):
    for b in envs:
        for i in range(positions.shape[1]):
            for j in range(positions.shape[1]):
                if adjacency[b, i, j]:
                    dx = positions[b, i, 0] - positions[b, j, 0]
                    dy = positions[b, i, 1] - positions[b, j, 1]
                    adjacency[b, i, j] = np.sqrt(dx * dx + dy * dy) < radius


def neighbour_lists(adjacency: np.ndarray, positions: np.ndarray) -> tuple[list[int], np.ndarray, np.ndarray]:
    """One graph (N, N) in compressed rows: robot i's neighbours are ``targets[starts[i]:starts[i + 1]]``
    (increasing; `targets` (E,) int64), at displacements p_j - p_i in the same rows of
    `displacements` (E, 2)."""
    starts, targets, displacements = _neighbour_lists(np.ascontiguousarray(adjacency, dtype=np.bool_),
                                                      np.ascontiguousarray(positions, dtype=np.float64))
    return starts.tolist(), targets, displacements


@numba.njit(cache=True)
def _neighbour_lists(adjacency, positions):
    n = adjacency.shape[0]
    starts = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        starts[i + 1] = starts[i] + adjacency[i].sum()
    targets = np.empty(starts[n], dtype=np.int64)
    displacements = np.empty((starts[n], 2))
    e = 0
    for i in range(n):
        for j in range(n):
            if adjacency[i, j]:
                targets[e] = j
                displacements[e, 0] = positions[j, 0] - positions[i, 0]
                displacements[e, 1] = positions[j, 1] - positions[i, 1]
                e += 1
    return starts, targets, displacements


def edge_list(adjacency: np.ndarray, positions: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Directed edge index (2, E), both directions, and weights scale·||p_i - p_j|| (E,) of one graph."""
    sources, targets = np.nonzero(adjacency)
    weights = scale * np.linalg.norm(positions[sources] - positions[targets], axis=-1)
    return np.stack([sources, targets]).astype(np.int64), weights
