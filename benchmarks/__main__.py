"""`python -m benchmarks COMMAND`: experiments, baselines and performance figures.

Commands: main (the README's main job), baselines, perf, calibrate, exploration, and the paper's
experiments exp1-exp4, qualitative and all.
"""

from __future__ import annotations

import argparse
import importlib

from coverage_env.cli import one_line_errors
from coverage_env.files import FolderInUse
from imitation.train import TrainingDiverged

COMMANDS = {
    "main": "benchmarks.main",
    "baselines": "benchmarks.baselines",
    "perf": "benchmarks.perf",
    "calibrate": "benchmarks.calibrate",
    "exploration": "benchmarks.exploration",
    "exp1": "benchmarks.experiments",
    "exp2": "benchmarks.experiments",
    "exp3": "benchmarks.experiments",
    "exp4": "benchmarks.experiments",
    "qualitative": "benchmarks.experiments",
    "all": "benchmarks.experiments",
}


def main(argv: list[str] | None = None) -> None:
    """Run the command line `argv` (default: ``sys.argv[1:]``). Bad arguments exit with argparse's
    one-line error (status 2); a refused dataset, checkpoint or setting (`ValueError`), a folder
    another writer holds (`FolderInUse`) or a model training that diverged (`TrainingDiverged`)
    exits with one line ``error: ...`` (status 1)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        modules[name] = module
        module.add_arguments(commands.add_parser(name, help=(module.__doc__ or "").splitlines()[0]))
    args = parser.parse_args(argv)
    with one_line_errors(ValueError, FolderInUse, TrainingDiverged):
        modules[args.command].run(args)


if __name__ == "__main__":
    main()
