"""`python -m benchmarks baselines`: Lloyd vs the clairvoyant expert on the paper config."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Mapping

import numpy as np

from benchmarks.evaluate import Evaluation, evaluate
from benchmarks.figures import reward_vs_time
from coverage_env.cli import nonnegative_int, output_folder, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import write_json_atomic
from coverage_env.seeds import TEST
from policies import ExpertPolicy, LloydPolicy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=positive_int, default=100, help="episodes per controller")
    parser.add_argument("--first-seed", type=nonnegative_int, default=TEST.first, help="seed of the first episode")
    parser.add_argument("--out", type=output_folder, default=Path("runs/baselines"), help="output folder")


def run(args: argparse.Namespace) -> dict[str, Evaluation]:
    config = CoverageConfig()
    seeds = range(args.first_seed, args.first_seed + args.trials)
    results = {
        "Lloyd": evaluate(LloydPolicy(), config, seeds, progress="Lloyd"),
        "Expert": evaluate(ExpertPolicy(), config, seeds, progress="Expert"),
    }
    write_results(results, args.out, "Lloyd vs clairvoyant expert (N=10, r=2)")
    return results


def write_results(results: Mapping[str, Evaluation], out: Path, title: str) -> None:
    """Print the table and write `summary.json`, `final.csv`, `per_step.csv`, `reward_vs_time.png`."""
    out.mkdir(parents=True, exist_ok=True)
    summary = {name: result.summary() for name, result in results.items()}
    print(format_table(summary))
    write_json_atomic(out / "summary.json", summary)
    write_json_atomic(out / "episodes.json", {name: r.to_json() for name, r in results.items()}, indent=None)
    with open(out / "final.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["controller", "seed", "final_reward", "final_peaks_covered"])
        for name, result in results.items():
            for seed, reward, peaks in zip(result.seeds, result.final_rewards, result.final_peaks):
                writer.writerow([name, int(seed), f"{reward:.6f}", f"{peaks:.4f}"])
    with open(out / "per_step.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["controller", "t", "mean_reward", "median_reward", "mean_peaks_covered"])
        for name, result in results.items():
            for t in range(result.rewards.shape[1]):
                writer.writerow([
                    name, t, f"{result.rewards[:, t].mean():.6f}", f"{np.median(result.rewards[:, t]):.6f}",
                    f"{np.nanmean(result.peaks[:, t]):.4f}",
                ])
    reward_vs_time(results, out / "reward_vs_time.png", title)
    print(f"wrote {out}/summary.json, final.csv, per_step.csv, episodes.json, reward_vs_time.png")


def format_table(summary: Mapping[str, Mapping[str, float]]) -> str:
    """A plain-text table of mean/median final J and peaks covered."""
    width = max(14, 2 + max(len(name) for name in summary))
    lines = [f"{'controller':<{width}}{'mean J':>10}{'median J':>10}{'peaks %':>9}{'episodes':>10}"]
    for name, row in summary.items():
        lines.append(
            f"{name:<{width}}{row['mean_final_reward']:>10.2f}{row['median_final_reward']:>10.2f}"
            f"{100 * row['mean_final_peaks_covered']:>9.1f}{row['episodes']:>10d}"
        )
    return "\n".join(lines)
