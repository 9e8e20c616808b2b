"""`python -m benchmarks calibrate`: sweep `init_spread` and report Lloyd's peaks covered at t = T.

The paper's Lloyd covers 45 % of the peaks; `config.CALIBRATED_INIT_SPREAD` is the value chosen
from this sweep so that ours covers 40-50 % over 100 seeds.
"""

from __future__ import annotations

import argparse

from benchmarks.evaluate import evaluate
from coverage_env.cli import nonnegative_float, nonnegative_int, output_file, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import write_json_atomic
from policies import LloydPolicy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spreads", type=nonnegative_float, nargs="+", default=[1.0, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0],
                        help="init_spread values to sweep")
    parser.add_argument("--trials", type=positive_int, default=100, help="episodes per spread")
    parser.add_argument("--first-seed", type=nonnegative_int, default=0, help="seed of the first episode")
    parser.add_argument("--out", type=output_file(".json"), default=None, help="optional JSON file for the sweep")


def run(args: argparse.Namespace) -> list[dict]:
    rows = []
    seeds = range(args.first_seed, args.first_seed + args.trials)
    print(f"{'init_spread':>11}{'peaks %':>9}{'mean J':>10}{'median J':>10}")
    for spread in args.spreads:
        summary = evaluate(LloydPolicy(), CoverageConfig(init_spread=spread), seeds).summary()
        rows.append({"init_spread": spread, **summary})
        print(
            f"{spread:>11.2f}{100 * summary['mean_final_peaks_covered']:>9.1f}"
            f"{summary['mean_final_reward']:>10.2f}{summary['median_final_reward']:>10.2f}",
            flush=True,
        )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out, rows)
    return rows
