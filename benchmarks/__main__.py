"""`python -m benchmarks COMMAND`: experiments, baselines and performance figures.

Commands: main (the README's main job), baselines, perf, calibrate, exploration, and the paper's
experiments exp1-exp4, qualitative and all.
"""

from __future__ import annotations

import argparse
import importlib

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
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        modules[name] = module
        module.add_arguments(commands.add_parser(name, help=(module.__doc__ or "").splitlines()[0]))
    args = parser.parse_args(argv)
    modules[args.command].run(args)


if __name__ == "__main__":
    main()
