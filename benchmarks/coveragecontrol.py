"""`python -m benchmarks coveragecontrol`: controllers on CoverageControl's task, as the field reports them.

The controllers: CoverageControl's three CVT baselines (`CONTROLLERS`, ``--controllers``) and
learned ones (``--models NAME_OR_PATH ...``: a shipped GNN's name, `GNNPolicy.pretrained`, or the
path of a ``.pt`` checkpoint, `GNNPolicy.from_checkpoint`; labelled by the name or the file's stem
in every output), each made by `make_controller`. A learned controller runs whatever team size,
world or radius its checkpoint was trained for; its checkpoint's weights sha256 and action gain
are recorded (``models`` in ``results.json``).

Every controller runs one episode on each world of a fixed, saved test set of
``coverage_env/CoverageControl-v0`` worlds (`CoverageConfig.coveragecontrol()`, seeds
`coverage_env.coveragecontrol`-documented below), through the batched policy protocol
(``policy.reset_batch(sim)``, then ``policy.act_batch(sim)`` at every step). The test set is a
folder with ``worlds.npz`` (per world: its seed, the mixture's means, sigmas and weights, and the
start positions) and ``manifest.json`` (the config, the seeds, the sha256 of ``worlds.npz`` and of
every world's float64 density raster). Anyone regenerates the same worlds from the seeds; the
command refuses a test set whose file or regenerated rasters do not match their checksums.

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
beside LPAC's published ratios) and ``normalized_cost.png``.

``--merge`` adds controllers to the result already in ``--out``: the controllers of its
``results.json`` are kept if its config, seeds and test-set sha256 are this run's (`ValueError`
saying what differs otherwise); this run computes only the models of ``--models`` and those CVTs
of ``--controllers`` the result lacks (a CVT's costs are fixed by those three; the clairvoyant,
the normalizer, is always among them), and writes them all as one result. A model joins the
committed 100-world result without rerunning the baselines::

    python -m benchmarks coveragecontrol --out results/coveragecontrol --merge --models paper-k2

``--transfer CASE ...`` runs the same controllers, after the main evaluation, on the transfer
cases of `benchmarks.coveragecontrol_transfer` (a 2048² world with the same robots and features,
or with the same per area; 16 or 64 robots; communication radius 64 or 256): each case on a saved
test set of its own, ``OUT/transfer/<case>/test_set`` (``--transfer-worlds`` worlds, default 20,
seeds from ``--first-seed`` on, as the main test set), into ``OUT/transfer/<case>/`` (the files
above; ``--merge`` applies to each case's folder), then the table ``OUT/transfer.json`` and
``OUT/transfer.md``, whose ``base`` row is the main result. ``--transfer-only`` skips the main
evaluation; the base row is then ``OUT/results.json`` where that holds this run's config.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.coveragecontrol_transfer import (
    TRANSFER,
    case_config,
    transfer_table,
    write_transfer,
)
from coverage_env.cli import existing_file, nonnegative_int, output_folder, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import sha256_file, write_json_atomic
from coverage_env.seeds import LARGE_TEST
from coverage_env.sim import CoverageSim
from policies import CentralizedCVT, ClairvoyantCVT, DecentralizedCVT, Policy

#: First seed of the CoverageControl test worlds (a range of its own, outside every range of
#: `coverage_env.seeds`: 5,000,000 .. 5,000,099 for the default 100 worlds).
FIRST_TEST_SEED = LARGE_TEST.first

CONTROLLERS = {"ClairvoyantCVT": ClairvoyantCVT, "CentralizedCVT": CentralizedCVT, "DecentralizedCVT": DecentralizedCVT}

#: Task variants: CoverageControl 1.3.1's ``Parameters()`` defaults (the registered task), or the
#: parameters of LPAC's released evaluation (``params/coverage_control_params.toml`` at v1.3.1:
#: ``MaxSigma = 60`` and ``TimeStep = 0.2`` s at ``MaxRobotSpeed = 5``, i.e. 1 unit per step; the
#: other values equal ``Parameters()``).
VARIANTS = {"parameters": {}, "lpac": {"sigma_range": (40.0, 60.0), "max_speed": 1.0}}

#: Mean cost over the horizon divided by the clairvoyant's, on CoverageControl's released
#: environments (an independent reproduction of LPAC, Agarwal et al., 2024).
PUBLISHED = {"LPAC": 1.98, "DecentralizedCVT": 2.59, "CentralizedCVT": 2.52}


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


def controller_label(name_or_path: str) -> str:
    """A controller's label in every output: its name, or a checkpoint path's file stem."""
    return Path(name_or_path).stem if name_or_path.endswith(".pt") else name_or_path


def make_controller(name_or_path: str) -> Policy:
    """A new controller: a CVT of `CONTROLLERS` or a shipped GNN by name, or the GNN of a ``.pt``
    checkpoint by its path."""
    if name_or_path in CONTROLLERS:
        return CONTROLLERS[name_or_path]()
    from policies.gnn import GNNPolicy

    if name_or_path.endswith(".pt"):
        return GNNPolicy.from_checkpoint(name_or_path)
    return GNNPolicy.pretrained(name_or_path)


def check_labels(models: Sequence[str]) -> None:
    """`ValueError` unless the `models` have labels of their own (`controller_label`), none a CVT's."""
    labels: dict[str, list[str]] = {}
    for model in [*CONTROLLERS, *models]:
        labels.setdefault(controller_label(model), []).append(model)
    clashes = [f"{label} ({', '.join(sources)})" for label, sources in labels.items() if len(sources) > 1]
    if clashes:
        raise ValueError(f"controllers must have distinct labels; these share one: {'; '.join(clashes)}")


def raster_sha256(density: np.ndarray) -> str:
    """sha256 of a density raster as contiguous float64 bytes."""
    return hashlib.sha256(np.ascontiguousarray(density, dtype=np.float64).tobytes()).hexdigest()


def write_test_set(folder: Path, config: CoverageConfig, seeds: Sequence[int]) -> dict[str, Any]:
    """Generate the worlds of `seeds` and save them with their manifest (see the module doc)."""
    folder.mkdir(parents=True, exist_ok=True)
    sim = CoverageSim(config)
    arrays: dict[str, list] = {"seeds": [], "means": [], "sigmas": [], "weights": [], "positions": []}
    hashes = []
    for seed in seeds:
        sim.reset(seeds=[seed])
        for name, value in (("seeds", seed), ("means", sim.means[0]), ("sigmas", sim.sigmas[0]),
                            ("weights", sim.weights[0]), ("positions", sim.positions[0])):
            arrays[name].append(np.array(value))
        hashes.append(raster_sha256(sim.density[0]))
    np.savez(folder / "worlds.npz", **{name: np.stack(values) for name, values in arrays.items()})
    manifest = {"task": "coverage_env/CoverageControl-v0", "config": config.to_json(), "seeds": [int(s) for s in seeds],
                "worlds_sha256": sha256_file(folder / "worlds.npz"), "raster_sha256": hashes,
                "raster": "float64 density raster (nx, ny), C order, Σ φ h² = 1"}
    write_json_atomic(folder / "manifest.json", manifest)
    return manifest


def load_test_set(folder: Path, config: CoverageConfig, seeds: Sequence[int]) -> dict[str, np.ndarray]:
    """The worlds of a saved test set, after checking its manifest against `config` and `seeds`
    and the checksum of ``worlds.npz``; `ValueError` otherwise."""
    manifest = json.loads((folder / "manifest.json").read_text())
    if CoverageConfig.from_json(manifest["config"]) != config:
        raise ValueError(f"test set {folder} was made for another config")
    if manifest["seeds"] != [int(s) for s in seeds]:
        raise ValueError(f"test set {folder} holds seeds {manifest['seeds'][0]}.. ({len(manifest['seeds'])} worlds), "
                         f"not {seeds[0]}.. ({len(seeds)})")
    if sha256_file(folder / "worlds.npz") != manifest["worlds_sha256"]:
        raise ValueError(f"{folder / 'worlds.npz'} does not match its sha256 in manifest.json")
    with np.load(folder / "worlds.npz") as data:
        worlds = {name: data[name] for name in data.files}
    worlds["raster_sha256"] = np.array(manifest["raster_sha256"])
    return worlds


def prepare_test_set(folder: Path, config: CoverageConfig, seeds: Sequence[int]) -> dict[str, np.ndarray]:
    """The worlds of `seeds` for `config` from the test set in `folder`: written if missing,
    verified otherwise (`load_test_set`). One test set serves every episode length: its manifest
    holds `config` with the task's 600 steps."""
    generation = config.replace(max_cycles=CoverageConfig.coveragecontrol().max_cycles)
    if not (folder / "manifest.json").exists():
        write_test_set(folder, generation, seeds)
    return load_test_set(folder, generation, seeds)


def run_controller(name: str, policy: Policy, config: CoverageConfig, worlds: dict[str, np.ndarray], batch: int,
                   progress: bool) -> np.ndarray:
    """(W, T + 1) CoverageControl costs of controller `policy` (labelled `name`) on every world
    (t = 0 .. T), `batch` worlds stepped together."""
    from tqdm import tqdm

    count, steps = len(worlds["seeds"]), config.max_cycles
    costs = np.zeros((count, steps + 1))
    bar = tqdm(total=count * steps, desc=name, unit="env-step", disable=not progress, leave=False)
    for begin in range(0, count, batch):
        chunk = slice(begin, min(count, begin + batch))
        seeds = [int(s) for s in worlds["seeds"][chunk]]
        sim = CoverageSim(config, n_envs=len(seeds))
        sim.reset(seeds=seeds, positions=worlds["positions"][chunk])
        for b, expected in enumerate(worlds["raster_sha256"][chunk]):
            if raster_sha256(sim.density[b]) != expected:
                raise ValueError(f"world of seed {seeds[b]} does not regenerate to its manifest's raster sha256")
        scale = 1.0 / (sim.density.reshape(len(seeds), -1).max(-1) * sim.domain.resolution**2)  # M.sum(), M.max() = 1
        policy.reset_batch(sim)
        costs[chunk, 0] = -sim.reward * scale
        for t in range(steps):
            sim.step(policy.act_batch(sim))
            costs[chunk, t + 1] = -sim.reward * scale
            bar.update(len(seeds))
    bar.close()
    return costs


def mean_se(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error of the mean along `axis`."""
    count = values.shape[axis]
    se = values.std(axis=axis, ddof=1) / np.sqrt(count) if count > 1 else np.zeros_like(values.mean(axis=axis))
    return values.mean(axis=axis), se


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The main evaluation (unless ``--transfer-only``), then the ``--transfer`` cases and their
    table; prints results.md, then transfer.md. Returns the main result, or with
    ``--transfer-only`` the transfer table."""
    if args.transfer_only and not args.transfer:
        raise ValueError("--transfer-only needs --transfer CASE ...")
    check_labels(args.models)
    config = CoverageConfig.coveragecontrol(**VARIANTS[args.params])
    if args.steps is not None:
        config = config.replace(max_cycles=args.steps)
    out = Path(args.out)
    base = None
    if not args.transfer_only:
        seeds = list(range(args.first_seed, args.first_seed + args.worlds))
        test_set = Path(args.test_set) if args.test_set is not None else out / "test_set"
        base = evaluate(args, config, seeds, out, test_set)
        print((out / "results.md").read_text())
    if not args.transfer:
        return base
    table = run_transfer(args, config, out, base if base is not None else result_of(out / "results.json", config))
    print((out / "transfer.md").read_text())
    return table if base is None else base


def run_transfer(args: argparse.Namespace, config: CoverageConfig, out: Path,
                 base: dict[str, Any] | None) -> dict[str, Any]:
    """Evaluate every ``--transfer`` case of `config` into ``out/transfer/<case>/`` and write the
    table (`write_transfer`) into `out`, its base row `base` (None: no base row); returns it."""
    seeds = list(range(args.first_seed, args.first_seed + args.transfer_worlds))
    cases = {}
    for case in dict.fromkeys(args.transfer):
        folder = out / "transfer" / case
        cases[case] = evaluate(args, case_config(config, case), seeds, folder, folder / "test_set", case)
    table = transfer_table(base, cases)
    write_transfer(table, out)
    return table


def result_of(path: Path, config: CoverageConfig) -> dict[str, Any] | None:
    """The result in `path` (a ``results.json``) if there is one and it is of `config`, else None."""
    if not path.exists():
        return None
    result = json.loads(path.read_text())
    return result if CoverageConfig.from_json(result["config"]) == config else None


def evaluate(args: argparse.Namespace, config: CoverageConfig, seeds: list[int], out: Path, test_set: Path,
             case: str | None = None) -> dict[str, Any]:
    """Run the controllers `args` asks for (``--controllers``, ``--models``; with ``--merge``,
    beside those `out` already holds, see the module doc) with `config` on the worlds of `seeds`
    from the test set in folder `test_set` (`prepare_test_set`), and write the result into `out`
    (`write_outputs`); returns it. `case`: the transfer case, None for the main evaluation."""
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    worlds = prepare_test_set(test_set, config, seeds)
    test_set_sha256 = json.loads((test_set / "manifest.json").read_text())["worlds_sha256"]
    previous = mergeable_result(out / "results.json", config, seeds, test_set_sha256) if args.merge else None
    kept = {} if previous is None else previous["costs"]
    asked = {name: name for name in ["ClairvoyantCVT", *args.controllers] if name not in kept}
    asked |= {controller_label(model): model for model in args.models}
    made = {name: (source, make_controller(source)) for name, source in asked.items()}  # a refusal comes before any run
    costs, seconds, models = {}, {}, {}
    for name, (source, policy) in made.items():
        begin = time.perf_counter()
        costs[name] = run_controller(name, policy, config, worlds, args.batch, not args.no_progress)
        seconds[name] = time.perf_counter() - begin
        if source not in CONTROLLERS:
            models[name] = {"source": source, "weights_sha256": policy.metadata["weights_sha256"],
                            "action_gain": policy.action_gain}
    reused = [name for name in kept if name not in costs]
    for name in reused:
        costs[name] = np.array(kept[name])
        seconds[name] = previous["summary"][name]["seconds"]
        if name in previous.get("models", {}):
            models[name] = previous["models"][name]
    order = list(dict.fromkeys(["ClairvoyantCVT", *kept, *asked]))
    costs = {name: costs[name] for name in order}
    published = PUBLISHED if case is None else {}
    results = {"task": "coverage_env/CoverageControl-v0", "params": args.params, "case": case,
               "changes": TRANSFER[case] if case is not None else {}, "config": config.to_json(), "seeds": seeds,
               "worlds": len(seeds), "steps": config.max_cycles, "test_set": str(test_set),
               "test_set_sha256": test_set_sha256, "summary": summarize(costs, seconds, published),
               "models": {name: models[name] for name in order if name in models}, "reused": reused,
               "published": published, "seconds": time.perf_counter() - started,
               "costs": {name: cost.tolist() for name, cost in costs.items()}}
    write_outputs(results, costs, out)
    return results


def mergeable_result(path: Path, config: CoverageConfig, seeds: list[int], test_set_sha256: str) -> dict[str, Any] | None:
    """The earlier result in `path` (a ``results.json``) that ``--merge`` keeps controllers of, or
    None if there is none; `ValueError` saying what differs unless it was made with `config`,
    `seeds` and the test set of sha256 `test_set_sha256`."""
    if not path.exists():
        return None
    previous = json.loads(path.read_text())
    theirs, ours = CoverageConfig.from_json(previous["config"]).to_json(), config.to_json()
    fields = [f"{key} {theirs.get(key, 'default')} there, {ours.get(key, 'default')} here"
              for key in dict.fromkeys([*theirs, *ours]) if theirs.get(key) != ours.get(key)]
    problems = [f"config ({'; '.join(fields)})"] if fields else []
    if previous["seeds"] != seeds:
        problems.append(f"seeds {previous['seeds'][0]}.. ({len(previous['seeds'])} worlds) there, "
                        f"{seeds[0]}.. ({len(seeds)}) here")
    if previous["test_set_sha256"] != test_set_sha256:
        problems.append(f"test set sha256 {previous['test_set_sha256'][:16]}… there, {test_set_sha256[:16]}… here")
    if problems:
        raise ValueError(f"--merge: {path} is of another evaluation: {'; '.join(problems)}; run without --merge "
                         "or into another --out")
    return previous


def summarize(costs: dict[str, np.ndarray], seconds: dict[str, float],
              published: dict[str, float]) -> dict[str, dict[str, Any]]:
    """Per controller: the ratios of the module doc (mean and s.e. over the worlds), its run time
    and its `published` horizon ratio (None where none is)."""
    clairvoyant, decentralized = costs["ClairvoyantCVT"], costs.get("DecentralizedCVT")
    summary = {}
    for name, cost in costs.items():
        ratio = cost.mean(axis=1) / clairvoyant.mean(axis=1)  # per world: mean over the horizon ÷ clairvoyant's
        final = cost[:, -1] / clairvoyant[:, -1]
        initial = cost[:, -1] / cost[:, 0]
        over = None if decentralized is None else mean_se(cost.mean(axis=1) / decentralized.mean(axis=1))
        summary[name] = {
            "horizon_ratio_mean": float(ratio.mean()), "horizon_ratio_se": float(mean_se(ratio)[1]),
            "over_decentralized_mean": None if over is None else float(over[0]),
            "over_decentralized_se": None if over is None else float(over[1]),
            "final_ratio_mean": float(final.mean()), "final_ratio_se": float(mean_se(final)[1]),
            "final_over_initial_mean": float(initial.mean()), "final_over_initial_se": float(mean_se(initial)[1]),
            "seconds": seconds[name], "published_horizon_ratio": published.get(name),
        }
    return summary


def write_outputs(results: dict[str, Any], costs: dict[str, np.ndarray], out: Path) -> None:
    """results.json, normalized_cost.csv, summary.csv, results.md and normalized_cost.png into `out`."""
    write_json_atomic(out / "results.json", results, indent=None)
    clairvoyant = costs["ClairvoyantCVT"]
    steps = clairvoyant.shape[1]
    with open(out / "normalized_cost.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        header = ["step"]
        columns = []
        for name, cost in costs.items():
            for label, normalized in (("over_clairvoyant", cost / clairvoyant), ("over_initial", cost / cost[:, :1])):
                mean, se = mean_se(normalized)
                header += [f"{name}_{label}_mean", f"{name}_{label}_se"]
                columns += [mean, se]
        writer.writerow(header)
        for t in range(steps):
            writer.writerow([t] + [f"{column[t]:.6g}" for column in columns])
    summary = results["summary"]
    with open(out / "summary.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        keys = list(next(iter(summary.values())))
        writer.writerow(["controller"] + keys)
        for name, row in summary.items():
            writer.writerow([name] + [row[k] for k in keys])
    (out / "results.md").write_text("\n".join(_markdown(results)) + "\n")
    _plot(costs, out / "normalized_cost.png")


def _markdown(results: dict[str, Any]) -> list[str]:
    """The lines of results.md."""
    config, case = results["config"], results["case"]
    changes = ", ".join(f"{field} {value:g}" for field, value in results["changes"].items())
    title = (f"# Controllers on coverage_env/CoverageControl-v0 ({results['worlds']} worlds, {results['steps']} steps, "
             f"params: {results['params']}{'' if case is None else f', transfer case {case}: {changes}'})")
    setting = (f"Config: world {config['width']:g} × {config['length']:g}, {config['n_robots']} robots, "
               f"{config['n_peaks']} features with σ {config['sigma_range']}, communication radius "
               f"{config['comm_radius']:g}, speed {config['max_speed']} per step (see "
               f"`benchmarks.coveragecontrol.VARIANTS`"
               f"{'' if case is None else ' and `benchmarks.coveragecontrol_transfer.TRANSFER`'}).")
    test_set = (f"Test set: `{results['test_set']}` (worlds.npz sha256 `{results['test_set_sha256'][:16]}…`), seeds "
                f"{results['seeds'][0]} .. {results['seeds'][-1]}. Run time {results['seconds']:.0f} s"
                f"{' (of this run, which kept controllers: see below)' if results['reused'] else ''}.")
    header = ("| controller | mean cost over horizon ÷ clairvoyant | ÷ DecentralizedCVT | final cost ÷ clairvoyant | "
              "final ÷ initial cost | published (horizon ÷ clairvoyant) | run time (s) |")
    lines = [title, "", setting, "", test_set, "", header, "|---|---|---|---|---|---|---|"]
    for name, row in results["summary"].items():
        published, over = row["published_horizon_ratio"], row["over_decentralized_mean"]
        over_text = "—" if over is None else f"{over:.3f} ± {row['over_decentralized_se']:.3f}"
        lines.append(
            f"| {name} | {row['horizon_ratio_mean']:.3f} ± {row['horizon_ratio_se']:.3f} | {over_text} | "
            f"{row['final_ratio_mean']:.3f} ± {row['final_ratio_se']:.3f} | "
            f"{row['final_over_initial_mean']:.3f} ± {row['final_over_initial_se']:.3f} | "
            f"{'—' if published is None else published} | {row['seconds']:.0f} |")
    if "LPAC" in results["published"]:
        lines.append(f"| LPAC (not run here) | — | — | — | — | {results['published']['LPAC']} | — |")
    notes = [("Mean ± standard error over worlds; ÷ DecentralizedCVT: the mean cost over the horizon ÷ "
              "DecentralizedCVT's, per world. Costs are CoverageControl's GetObjectiveValue (raster max scaled to 1).")]
    if results["models"]:
        notes.append("Learned controllers: " + "; ".join(
            f"{name}: `{model['source']}` (weights sha256 `{model['weights_sha256'][:16]}…`, action gain "
            f"{model['action_gain']:g})" for name, model in results["models"].items()) + ".")
    if results["reused"]:
        notes.append(f"Kept from this folder's earlier result (`--merge`: same config, seeds and test set), with "
                     f"their run times then: {', '.join(results['reused'])}.")
    if results["published"]:
        notes.append("Published ratios: the independent reproduction of LPAC (Agarwal et al., 2024) on "
                     "CoverageControl's released environments; these worlds are ours (same "
                     "generation parameters, our seeds), so the comparison is of the protocol, not the same worlds.")
    for note in notes:
        lines += ["", note]
    return lines


def _plot(costs: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    clairvoyant = costs["ClairvoyantCVT"]
    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, cost in costs.items():
        for axis, normalized in zip(axes, (cost / clairvoyant, cost / cost[:, :1])):
            mean, se = mean_se(normalized)
            steps = np.arange(len(mean))
            axis.plot(steps, mean, label=name)
            axis.fill_between(steps, mean - se, mean + se, alpha=0.25)
    axes[0].set(xlabel="step", ylabel="cost ÷ clairvoyant's cost", title="normalized by ClairvoyantCVT")
    axes[1].set(xlabel="step", ylabel="cost ÷ initial cost", title="normalized by the initial cost", yscale="log")
    axes[0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
