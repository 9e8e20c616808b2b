"""Choosing a trained GNN's action gain (`policies.gnn.GNNPolicy`'s ``action_gain``) on held-out episodes.

A network trained by mean squared error on the expert's max-speed moves learns their average where
the goal is ambiguous, a shorter vector, so its robots crawl while the expert's would run. A gain g
multiplies the outputs before the speed limit; `sweep_action_gain` scores each candidate g by the
mean final coverage reward J over the same episodes and `select_action_gain` keeps the best.
Keep the seeds apart from training and test seeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from coverage_env.cli import nonnegative_int, positive_int
from coverage_env.config import CoverageConfig, check_fields, is_int
from coverage_env.seeds import VALIDATION
from imitation.train import final_rewards
from policies.gnn import CoverageGNN, GNNPolicy


@dataclass(frozen=True)
class GainConfig:
    """The sweep settings of ``python -m imitation gain``, each an option of it (``--episodes``, ...)."""

    episodes: int = field(default=2000, metadata={"type": positive_int})
    """Episodes each candidate gain is scored on."""
    first_seed: int = field(default=VALIDATION.first, metadata={"type": nonnegative_int})
    """Seed of the first of those episodes."""

    def __post_init__(self) -> None:
        check_fields(self, {"episodes": (lambda v: is_int(v) and v >= 1, "must be an integer >= 1"),
                            "first_seed": (lambda v: is_int(v) and v >= 0, "must be an integer >= 0")})

    def seeds(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.episodes))

def sweep_action_gain(
    model: CoverageGNN, env_config: CoverageConfig, seeds: Sequence[int], gains: Sequence[float],
    communication: bool = True, edge_radius: float | None = None,
) -> list[dict]:
    """For each gain: {"gain", "mean", "sem", "median"} of the final J over `seeds`, the model
    deployed with `edge_radius` (a checkpoint's ``metadata["edge_radius"]``, see `GNNPolicy`)."""
    if not len(seeds):
        raise ValueError("sweep_action_gain needs at least one seed")
    table = []
    for gain in gains:
        policy = GNNPolicy(model, communication=communication, action_gain=gain, edge_radius=edge_radius)
        rewards = final_rewards(policy, env_config, seeds)
        table.append({"gain": float(gain), "mean": float(rewards.mean()),
                      "sem": float(rewards.std(ddof=1) / np.sqrt(len(rewards))) if len(rewards) > 1 else float("nan"),
                      "median": float(np.median(rewards))})
    return table


def select_action_gain(
    model: CoverageGNN, env_config: CoverageConfig, seeds: Sequence[int], gains: Sequence[float],
    communication: bool = True, edge_radius: float | None = None,
) -> tuple[float, list[dict]]:
    """The gain with the highest mean final J over `seeds`, and the sweep's table."""
    if not len(gains):
        raise ValueError("select_action_gain needs at least one candidate gain")
    table = sweep_action_gain(model, env_config, seeds, gains, communication, edge_radius)
    best = max(table, key=lambda row: row["mean"])
    return best["gain"], table
