"""`python -m benchmarks coveragecontrol`: controllers on CoverageControl's task, as the field reports them.

The controllers: CoverageControl's three CVT baselines (`CONTROLLERS`, ``--controllers``) and
learned ones (``--models NAME_OR_PATH ...``: a shipped GNN's name, `GNNPolicy.pretrained`, or the
path of a ``.pt`` checkpoint, `GNNPolicy.from_checkpoint`; labelled by the name or the file's stem
in every output), each made by `evaluation.make_controller`. A learned controller runs whatever team size,
world or radius its checkpoint was trained for; its checkpoint's weights sha256 and action gain
are recorded (``models`` in ``results.json``).

Every controller runs one episode on each world of a fixed, saved test set of
``coverage_env/CoverageControl-v0`` worlds (`CoverageConfig.coveragecontrol()`, seeds
`coverage_env.coveragecontrol`-documented below), through the batched policy protocol
(``policy.reset_batch(sim)``, then ``policy.act_batch(sim)`` at every step). The test set is a
folder with ``worlds.npz`` (per world: its seed, the mixture's means, sigmas and weights, and the
start positions) and ``manifest.json`` (the config, the seeds, the sha256 of ``worlds.npz`` and of
every world's float64 density raster). Anyone regenerates the same worlds from the seeds; the
command regenerates every world of a test set it reads and refuses one whose file does not match
its checksum, or whose worlds (rasters, mixtures, start positions) differ from the regenerated
ones (`test_set.load_test_set`).

Reported as CoverageControl / LPAC report it: the cost (CoverageControl's ``GetObjectiveValue``,
i.e. -J times the raster sum with the raster's maximum scaled to 1) at every step t = 0 .. T,
divided by the clairvoyant's cost at the same step on the same world (and, separately, by the
world's initial cost); mean ± standard error over the worlds. The headline number per controller
is the mean cost over the horizon divided by the clairvoyant's mean cost over the horizon, per
world, then averaged (mean ± s.e.); the same divided by DecentralizedCVT's is reported beside it.

``--params lpac`` runs the parameters of LPAC's released evaluation instead (σ up to 60, 1 unit
per step; `VARIANTS`), the setting of the published ratios.

Writes into ``--out``: ``results.json`` (every number: per controller, per world, per step),
``normalized_cost.csv`` (per step mean and s.e.), ``summary.csv``, ``results.md`` (the table,
beside LPAC's published ratios, also printed) and ``normalized_cost.png``. The command holds
``--out``'s `coverage_env.files.writer_lock` from start to end (a second run into the same folder
is refused, `FolderInUse`), writes every file atomically and ``results.json`` last, and writes a
missing test set under the test set folder's own lock.

``--merge`` adds controllers to the result already in ``--out``: its ``results.json`` is checked
first (`evaluation.read_result`: the keys, the costs' shapes and finite values, the seeds, the config, and
the summary recomputed from the costs; `ValueError` naming the field otherwise, before anything is
run or written), and its controllers are kept if its config, seeds and test-set sha256 are this
run's (`ValueError` saying what differs otherwise); this run computes only the models of
``--models`` and those CVTs of ``--controllers`` the result lacks (a CVT's costs are fixed by
those three; the clairvoyant, the normalizer, is always among them), and writes them all as one
result. A model joins the committed 100-world result without rerunning the baselines::

    python -m benchmarks coveragecontrol --out results/coveragecontrol --merge --models paper-k2

``--transfer CASE ...`` runs the same controllers, after the main evaluation, on the transfer
cases of `transfer` (a 2048² world with the same robots and features,
or with the same per area; 16 or 64 robots; communication radius 64 or 256; position estimates with
noise of σ = 1, 5 or 10 world units): each case on a saved
test set of its own, ``OUT/transfer/<case>/test_set`` (``--transfer-worlds`` worlds, default 20,
seeds from ``--first-seed`` on, as the main test set), into ``OUT/transfer/<case>/`` (the files
above; ``--merge`` applies to each case's folder), then the table ``OUT/transfer.json`` and
``OUT/transfer.md``, whose ``base`` row is the main result. ``--transfer-only`` skips the main
evaluation; the base row is then ``OUT/results.json`` where that holds this run's config.

The package: this module is the command (its options and `run`); `test_set` makes, saves and
verifies the test sets; `evaluation` runs the controllers and reads stored results; `report`
computes the ratios and writes the files; `transfer` holds the transfer cases and their table;
`speed` compares our speed with CoverageControl's, timed by `timing_inside_coveragecontrol`, the
script that runs in CoverageControl's own environment.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from benchmarks.coveragecontrol.evaluation import (
    CONTROLLERS,
    check_labels,
    evaluate,
    mergeable_result,
    result_of,
)
from benchmarks.coveragecontrol.report import results_markdown
from benchmarks.coveragecontrol.test_set import FIRST_TEST_SEED
from benchmarks.coveragecontrol.transfer import (
    TRANSFER,
    case_config,
    transfer_markdown,
    transfer_table,
    write_transfer,
)
from coverage_env.cli import existing_file, nonnegative_int, output_folder, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import writer_lock

#: Task variants: CoverageControl 1.3.1's ``Parameters()`` defaults (the registered task), or the
#: parameters of LPAC's released evaluation (``params/coverage_control_params.toml`` at v1.3.1:
#: ``MaxSigma = 60`` and ``TimeStep = 0.2`` s at ``MaxRobotSpeed = 5``, i.e. 1 unit per step; the
#: other values equal ``Parameters()``).
VARIANTS = {"parameters": {}, "lpac": {"sigma_range": (40.0, 60.0), "max_speed": 1.0}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--worlds", type=positive_int, default=100, help="worlds in the test set")
    parser.add_argument("--first-seed", type=nonnegative_int, default=FIRST_TEST_SEED, help="seed of the first world")
    parser.add_argument("--steps", type=positive_int, default=None, help="episode length (when not given: the task's 600)")
    parser.add_argument("--params", choices=sorted(VARIANTS), default="parameters",
                        help="'parameters': CoverageControl's Parameters() (the registered task); "
                             "'lpac': LPAC's released evaluation parameters (sigma 40-60, 1 unit per step)")
    parser.add_argument("--batch", type=positive_int, default=10, help="worlds stepped together")
    parser.add_argument("--test-set", type=output_folder, default=None,
                        help="test-set folder (when not given: OUT/test_set); written if missing, verified if present")
    parser.add_argument("--controllers", nargs="+", choices=sorted(CONTROLLERS), default=list(CONTROLLERS),
                        help="CVT controllers to run (the clairvoyant, the normalizer, always is; with --merge, those "
                             "OUT/results.json holds are kept)")
    parser.add_argument("--models", nargs="+", type=model_spec, default=[], metavar="NAME_OR_PATH",
                        help="learned controllers: shipped GNN names (e.g. paper-k2) or paths of .pt checkpoints, "
                             "labelled by the name or the file's stem")
    parser.add_argument("--merge", action="store_true",
                        help="keep the controllers of OUT/results.json (same config, seeds and test set) and compute "
                             "only --models and the CVTs it lacks")
    parser.add_argument("--transfer", nargs="+", choices=list(TRANSFER), default=[], metavar="CASE",
                        help=f"transfer cases to run after the main evaluation, each into OUT/transfer/CASE, and the "
                             f"table OUT/transfer.md: {', '.join(TRANSFER)}")
    parser.add_argument("--transfer-worlds", type=positive_int, default=20,
                        help="worlds in each transfer case's test set (seeds from --first-seed)")
    parser.add_argument("--transfer-only", action="store_true", help="run the --transfer cases, not the main evaluation")
    parser.add_argument("--out", type=output_folder, default=Path("runs/coveragecontrol"), help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def model_spec(text: str) -> str:
    """The argparse type of ``--models``: the path of a ``.pt`` file that exists, or the name of
    a shipped GNN (`policies.gnn.available_checkpoints`)."""
    if text.endswith(".pt"):
        existing_file(text)
        return text
    from policies.gnn import available_checkpoints

    names = available_checkpoints()
    if text not in names:
        raise argparse.ArgumentTypeError(f"{text!r} is neither a .pt checkpoint path nor a shipped GNN "
                                         f"({', '.join(names) or 'none installed'})")
    return text


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The main evaluation (unless ``--transfer-only``), then the ``--transfer`` cases and their
    table, holding the writer lock of ``--out``; prints results.md, then transfer.md, as written.
    Every stored result it reads (``--merge``, the base row of ``--transfer-only``) is checked
    before any evaluation. Returns the main result, or with ``--transfer-only`` the transfer table."""
    if args.transfer_only and not args.transfer:
        raise ValueError("--transfer-only needs --transfer CASE ...")
    check_labels(args.models)
    config = CoverageConfig.coveragecontrol(**VARIANTS[args.params])
    if args.steps is not None:
        config = config.replace(max_cycles=args.steps)
    out = Path(args.out)
    with writer_lock(out):
        plan = evaluations(args, config, out)
        previous = {case: mergeable_result(folder / "results.json", settings, seeds) if args.merge else None
                    for case, (settings, seeds, folder, _) in plan.items()}
        stored_base = result_of(out / "results.json", config) if args.transfer_only else None
        results = {case: evaluate(args, settings, seeds, folder, test_set, previous[case], case)
                   for case, (settings, seeds, folder, test_set) in plan.items()}
        base = results.pop(None, None)
        if base is not None:
            print(results_markdown(base))
        if not args.transfer:
            return base
        table = transfer_table(base if base is not None else stored_base, results)
        write_transfer(table, out)
        print(transfer_markdown(table))
    return table if base is None else base


def evaluations(args: argparse.Namespace, config: CoverageConfig,
                out: Path) -> dict[str | None, tuple[CoverageConfig, list[int], Path, Path]]:
    """The evaluations `args` asks for, in order: {case (None for the main one): (its config, its
    seeds, its result folder, its test set folder)}; each ``--transfer`` case of `config` goes
    into ``out/transfer/<case>/``."""
    plan = {}
    if not args.transfer_only:
        test_set = Path(args.test_set) if args.test_set is not None else out / "test_set"
        plan[None] = (config, list(range(args.first_seed, args.first_seed + args.worlds)), out, test_set)
    seeds = list(range(args.first_seed, args.first_seed + args.transfer_worlds))
    for case in dict.fromkeys(args.transfer):
        folder = out / "transfer" / case
        plan[case] = (case_config(config, case), seeds, folder, folder / "test_set")
    return plan
