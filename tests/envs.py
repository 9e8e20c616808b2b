"""Helpers shared by the environment tests."""

from __future__ import annotations

import numpy as np
from matplotlib.path import Path

from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv

ENV_ID = "coverage_env/Coverage-v0"

#: The short episodes and the cheap expert of the dataset and training tests.
SMALL = CoverageConfig(max_cycles=8)
EXPERT = {"n_runs": 2, "max_iterations": 20}


def random_actions(env, rng, scale=1.0):
    return {agent: (scale * rng.uniform(-1, 1, 2)).astype(np.float32) for agent in env.agents}


def snapshot(env: CoverageEnv):
    """Everything a step may change, as bytes (bit-identity)."""
    sim = env.sim
    return (
        sim.positions.tobytes(),
        sim.steps.tobytes(),
        sim.reward.tobytes(),
        sim.previous_reward.tobytes(),
        sim.features().tobytes(),
        tuple(env.agents),
        len(env.trails),
    )


def inside_polygon(polygon: np.ndarray, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Points inside `polygon` or within `tol` of its boundary."""
    inside = Path(polygon).contains_points(points)
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0.0, 1.0)
    gap = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(-1)
    return inside | (gap <= tol)
