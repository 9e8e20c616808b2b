"""`python -m benchmarks exploration`: where a controller's cost comes from.

A decentralized controller can only cover a peak that some robot has sensed. `explore` runs one
episode per seed and records, per episode, how many peaks no robot ever had within sensing range
(``never_sensed``), how many were sensed at some step but are not covered at the end
(``sensed_then_left``), and how the robots moved: mean path length, mean net displacement and the
share of consecutive moves that reverse direction (negative dot product). `cost_by_unsensed_peaks`
splits the total cost -Σ J by the number of peaks never sensed.

Example: ``python -m benchmarks exploration --policy paper-k2-dagger --episodes 1000``
(the default seeds, 2,000,000 on, are the validation range: no training and no test seeds).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from coverage_env.cli import nonnegative_int, output_file, positive_float, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import write_json_atomic
from coverage_env.seeds import VALIDATION
from coverage_env.sim import peaks_sensed
from policies.rollout import rollout

_MOVING = 1e-3


@dataclass(frozen=True)
class ExplorationRecord:
    """Per-episode results of `explore`.

    Attributes:
        final_rewards: (E,) J at the end.
        never_sensed: (E,) peaks that no robot had within sensing range at any step t = 0 .. T.
        sensed_then_left: (E,) peaks sensed at some step but not covered at the end.
        path_length: (E,) distance travelled, mean over robots.
        net_displacement: (E,) distance from start to end, mean over robots.
        reversals: (E,) share of pairs of consecutive moves (both longer than 1e-3) whose dot
            product is negative (NaN where no robot made two such moves).
    """

    final_rewards: np.ndarray
    never_sensed: np.ndarray
    sensed_then_left: np.ndarray
    path_length: np.ndarray
    net_displacement: np.ndarray
    reversals: np.ndarray


def explore(policy: Any, config: CoverageConfig, seeds: Sequence[int]) -> ExplorationRecord:
    """Run `policy` (batched protocol) for one episode per seed and record its exploration."""
    if config.density is not None:
        raise ValueError("explore needs mixture peaks; this config has a user density raster")
    episodes = rollout(policy, config, seeds, record=("positions", "reward", "means"))
    positions, rewards = episodes["positions"], episodes["reward"]
    sensed = peaks_sensed(episodes["means"][:, None], positions, config.sensing_radius)  # (E, T + 1, K)
    ever_sensed, covered = sensed.any(axis=1), sensed[:, -1]
    moves = np.diff(positions, axis=1)
    lengths = np.linalg.norm(moves, axis=-1)
    both = (lengths[:, 1:] > _MOVING) & (lengths[:, :-1] > _MOVING)
    reversed_moves = (both & (np.einsum("etnk,etnk->etn", moves[:, 1:], moves[:, :-1]) < 0)).sum(axis=(1, 2))
    move_pairs = both.sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        reversals = np.where(move_pairs > 0, reversed_moves / move_pairs, np.nan)
    return ExplorationRecord(
        final_rewards=rewards[:, -1].astype(np.float64),
        never_sensed=(~ever_sensed).sum(-1),
        sensed_then_left=(ever_sensed & ~covered).sum(-1),
        path_length=lengths.sum(axis=1).mean(-1),
        net_displacement=np.linalg.norm(positions[:, -1] - positions[:, 0], axis=-1).mean(-1),
        reversals=reversals,
    )


def cost_by_unsensed_peaks(record: ExplorationRecord) -> list[dict[str, float]]:
    """One row per number k of peaks never sensed that occurs: episodes, mean J, share of the cost."""
    total_cost = -record.final_rewards.sum()
    rows = []
    for k in np.unique(record.never_sensed):
        chosen = record.never_sensed == k
        rows.append({
            "never_sensed": int(k),
            "episodes": int(chosen.sum()),
            "mean_final_reward": float(record.final_rewards[chosen].mean()),
            "cost_share": float(-record.final_rewards[chosen].sum() / total_cost) if total_cost else float("nan"),
        })
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="paper-k2-dagger",
                        help="a shipped GNN checkpoint name or path, or 'lloyd' or 'expert'")
    parser.add_argument("--action-gain", type=positive_float, default=None,
                        help="a GNN's action gain (when not given: the one stored in its checkpoint)")
    parser.add_argument("--episodes", type=positive_int, default=1000, help="episodes")
    parser.add_argument("--first-seed", type=nonnegative_int, default=VALIDATION.first, help="seed of the first episode")
    parser.add_argument("--out", type=output_file(".json"), default=None,
                        help="also write the printed figures to this JSON file")


def make_policy(name: str, action_gain: float | None) -> Any:
    """'lloyd', 'expert', or a GNN checkpoint (shipped name or path)."""
    from policies import ExpertPolicy, LloydPolicy
    from policies.gnn import GNNPolicy, available_checkpoints

    if name == "lloyd":
        return LloydPolicy()
    if name == "expert":
        return ExpertPolicy()
    if name in available_checkpoints():
        return GNNPolicy.pretrained(name, action_gain=action_gain)
    return GNNPolicy.from_checkpoint(name, action_gain=action_gain)


def run(args: argparse.Namespace) -> None:
    seeds = range(args.first_seed, args.first_seed + args.episodes)
    record = explore(make_policy(args.policy, args.action_gain), CoverageConfig(), seeds)
    print(f"{args.policy} on seeds {seeds.start}-{seeds.stop - 1}: mean final J {record.final_rewards.mean():.2f}")
    print(f"peaks never sensed per episode {record.never_sensed.mean():.2f}, "
          f"sensed and then left {record.sensed_then_left.mean():.2f}")
    print(f"per robot: path {record.path_length.mean():.2f}, net displacement {record.net_displacement.mean():.2f}, "
          f"reversing moves {100 * np.nanmean(record.reversals):.1f} %")
    print(f"{'never sensed':>12} {'episodes':>9} {'mean J':>9} {'cost share':>11}")
    split = cost_by_unsensed_peaks(record)
    for row in split:
        print(f"{row['never_sensed']:>12} {row['episodes']:>9} {row['mean_final_reward']:>9.2f} "
              f"{100 * row['cost_share']:>10.1f} %")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out, {
            "policy": args.policy, "action_gain": args.action_gain, "seeds": [seeds.start, seeds.stop - 1],
            "mean_final_reward": record.final_rewards.mean(), "never_sensed": record.never_sensed.mean(),
            "sensed_then_left": record.sensed_then_left.mean(), "path_length": record.path_length.mean(),
            "net_displacement": record.net_displacement.mean(), "reversals": np.nanmean(record.reversals),
            "cost_by_unsensed_peaks": split,
        })
