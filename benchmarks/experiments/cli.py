"""The command line of the experiments: `add_arguments`, `context_from_args` and `run`."""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from benchmarks.experiments.context import Context
from benchmarks.experiments.modes import MODES
from benchmarks.experiments.report import write_report
from benchmarks.experiments.runners import EXPERIMENTS, RUNNERS
from benchmarks.models import ModelCache
from coverage_env.cli import nonnegative_int, output_folder, positive_int
from coverage_env.files import write_json_atomic
from coverage_env.seeds import TEST, check_disjoint


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of every experiment command; the command's description (its summary in
    `benchmarks.__main__.COMMANDS`) gains a pointer to the modes' sizes."""
    parser.description = (f"{parser.description or 'The paper experiments'}. "
                          "See `python -m pydoc benchmarks.experiments` for the sizes of each mode.")
    parser.add_argument("--out", type=output_folder, default=None,
                        help="output folder of this run (when not given: runs/experiments, runs/experiments-quick with --quick)")
    parser.add_argument("--models", type=output_folder, default=Path("runs/models"),
                        help="model cache folder")
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="20 trials and small training sets (all: <= 10 min)")
    size.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--trials", type=positive_int, default=None,
                        help="episodes per controller and cell (when not given: the mode's, 100 in the full mode)")
    parser.add_argument("--first-seed", type=nonnegative_int, default=TEST.first,
                        help="seed of the first evaluation episode")
    parser.add_argument("--no-shipped", action="store_true",
                        help="train the N=10, r=2 models too instead of using the shipped checkpoints")
    parser.add_argument("--train-episodes", type=positive_int, default=None,
                        help="override the expert episodes per model")
    parser.add_argument("--epochs", type=positive_int, default=None, help="override the behaviour-cloning epochs")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="data-generation processes (when not given: all cores)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def context_from_args(args: argparse.Namespace) -> Context:
    mode = MODES["tiny" if args.tiny else "quick" if args.quick else "full"]
    changes = {}
    if args.train_episodes is not None:
        changes["episodes"] = args.train_episodes
    if args.epochs is not None:
        changes["train"] = dataclasses.replace(mode.sizes.train, epochs=args.epochs)
    if args.workers is not None:
        changes["workers"] = args.workers
    if changes:
        mode = dataclasses.replace(mode, sizes=dataclasses.replace(mode.sizes, **changes))
    trials = mode.trials if args.trials is None else args.trials
    sizes = mode.sizes
    check_disjoint(training=range(sizes.first_seed, sizes.first_seed + sizes.episodes),
                   evaluation=range(args.first_seed, args.first_seed + max(trials, mode.candidates)))
    out = args.out or Path("runs/experiments-quick" if args.quick else "runs/experiments-tiny" if args.tiny
                           else "runs/experiments")
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.no_progress
    models = ModelCache(args.models, use_shipped=mode.use_shipped and not args.no_shipped, progress=progress)
    return Context(mode, out, models, trials, args.first_seed, progress)


def run(args: argparse.Namespace) -> dict:
    ctx = context_from_args(args)
    names = list(EXPERIMENTS) if args.command == "all" else [args.command]
    run_path = ctx.out / "run.json"
    record = json.loads(run_path.read_text()) if run_path.exists() else {}
    record.update({"mode": ctx.mode.name, "trials": ctx.trials, "first_seed": ctx.first_seed,
                   "sizes": dataclasses.asdict(ctx.mode.sizes), "episode_length": ctx.base.max_cycles,
                   "evaluated_expert": dict(ctx.mode.expert)})
    seconds = record.setdefault("seconds", {})
    outputs = {}
    total = time.perf_counter()
    for name in names:
        print(f"=== {name} ({ctx.mode.name} mode, {ctx.trials} trials) -> {ctx.out / name}", flush=True)
        tick = time.perf_counter()
        outputs[name] = RUNNERS[name](ctx)
        seconds[name] = round(time.perf_counter() - tick, 1)
        record["models"] = _merge_models(record.get("models", []), ctx.models.resolved())
        write_json_atomic(run_path, record)
        write_report(ctx.out)
    if args.command == "all":
        seconds["all"] = round(time.perf_counter() - total, 1)
        write_json_atomic(run_path, record)
    report = write_report(ctx.out)
    print(f"wrote {report} ({', '.join(f'{k} {v:.0f} s' for k, v in seconds.items())})")
    return outputs


def _merge_models(old: list[dict], new: list[dict]) -> list[dict]:
    merged = {model["identity"]: model for model in old}
    merged.update({model["identity"]: model for model in new})
    return list(merged.values())
