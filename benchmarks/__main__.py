"""`python -m benchmarks COMMAND`: experiments, baselines and performance figures.

Commands: main (the README's main job), baselines, perf, calibrate, exploration, coveragecontrol
(the large-world task), marl (TorchRL's MAPPO on CoverageRL-v0), and the paper's experiments
exp1-exp4, qualitative and all.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from contextlib import contextmanager
from typing import Iterator

from coverage_env.cli import one_line_errors
from coverage_env.files import FolderInUse

#: Every command: the module that runs it (its `add_arguments(parser)` and `run(args)`) and its
#: one-line summary. Only the module of the command given is imported.
COMMANDS = {
    "main": ("benchmarks.main", "the README's main job: the shipped GNNs vs Lloyd and the expert, "
             "with 95 % bootstrap intervals"),
    "baselines": ("benchmarks.baselines", "Lloyd vs the clairvoyant expert on the paper config"),
    "perf": ("benchmarks.perf", "the performance figures of docs/performance.md, as medians"),
    "calibrate": ("benchmarks.calibrate", "sweep init_spread and report Lloyd's peaks covered at t = T"),
    "exploration": ("benchmarks.exploration", "where a controller's cost comes from (peaks never sensed, paths)"),
    "exp1": ("benchmarks.experiments",
             "Experiment 1: Lloyd vs GNN (K=2) vs expert, reward advantage, peaks covered, histogram"),
    "exp2": ("benchmarks.experiments", "Experiment 2: GNNs with K = 0, 1, 2 hops and the communication ablation"),
    "exp3": ("benchmarks.experiments", "Experiment 3: GNNs trained with r in {1,2,3,4}, tested on each (heatmap)"),
    "exp4": ("benchmarks.experiments", "Experiment 4: GNNs trained with N in {5,10,20,30}, tested on each (heatmap)"),
    "qualitative": ("benchmarks.experiments", "trajectory figures (paper Fig. 7) and episode GIFs"),
    "all": ("benchmarks.experiments", "every paper experiment (exp1-4, qualitative), sharing models"),
    "marl": ("benchmarks.marl", "TorchRL's sota MAPPO recipe on coverage_env/CoverageRL-v0 for a time budget, "
             "evaluation return vs Lloyd's"),
    "coveragecontrol": ("benchmarks.coveragecontrol",
                        "controllers (CVT baselines, learned GNNs) on coverage_env/CoverageControl-v0's saved "
                        "test set, normalized cost; transfer cases"),
}


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's formatter that appends each option's default to its help, so that no help text
    repeats it; a default of None, False or [] is not shown: the help says what leaving the option
    out does."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.default == []:
            return action.help
        return super()._get_help_string(action)


def main(argv: list[str] | None = None) -> None:
    """Run the command line `argv` (default: ``sys.argv[1:]``). Bad arguments exit with argparse's
    one-line error (status 2); a refused dataset, checkpoint or setting (`ValueError`), a folder
    another writer holds (`FolderInUse`) or a model training that diverged (`TrainingDiverged`)
    exits with one line ``error: ...`` (status 1)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    for name, (_, summary) in COMMANDS.items():
        # Its arguments are left to the command's own parser, made once the command is known.
        commands.add_parser(name, help=summary.replace("%", "%%"), add_help=False)
    known, rest = parser.parse_known_args(argv)
    module_name, summary = COMMANDS[known.command]
    module = importlib.import_module(module_name)
    command = argparse.ArgumentParser(prog=f"{parser.prog} {known.command}", description=summary,
                                      formatter_class=DefaultsHelpFormatter)
    module.add_arguments(command)
    args = command.parse_args(rest, namespace=argparse.Namespace(command=known.command))
    with _refusals_in_one_line():
        module.run(args)


@contextmanager
def _refusals_in_one_line() -> Iterator[None]:
    """`one_line_errors` for `ValueError`, `FolderInUse` and `TrainingDiverged`, the last looked up
    as an error arrives: in `imitation.train` if the command has loaded it (it needs torch; a
    command that has not cannot raise it)."""
    try:
        yield
    except Exception:
        training = sys.modules.get("imitation.train")
        with one_line_errors(ValueError, FolderInUse, *(() if training is None else (training.TrainingDiverged,))):
            raise


if __name__ == "__main__":
    main()
