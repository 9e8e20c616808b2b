"""`python -m benchmarks coveragecontrol`: the CVT baselines on CoverageControl's task, as the field reports them.

Every controller runs one episode on each world of a fixed, saved test set of
``coverage_env/CoverageControl-v0`` worlds (`CoverageConfig.coveragecontrol()`, seeds
`coverage_env.coveragecontrol`-documented below). The test set is a folder with ``worlds.npz``
(per world: its seed, the mixture's means, sigmas and weights, and the start positions) and
``manifest.json`` (the config, the seeds, the sha256 of ``worlds.npz`` and of every world's
float64 density raster). Anyone regenerates the same worlds from the seeds; the command refuses a
test set whose file or regenerated rasters do not match their checksums.

Reported as CoverageControl / LPAC report it: the cost (CoverageControl's ``GetObjectiveValue``,
i.e. -J times the raster sum with the raster's maximum scaled to 1) at every step t = 0 .. T,
divided by the clairvoyant's cost at the same step on the same world (and, separately, by the
world's initial cost); mean ± standard error over the worlds. The headline number per controller
is the mean cost over the horizon divided by the clairvoyant's mean cost over the horizon, per
world, then averaged (mean ± s.e.).

``--params lpac`` runs the parameters of LPAC's released evaluation instead (σ up to 60, 1 unit
per step; `VARIANTS`), the setting of the published ratios.

Writes into ``--out``: ``results.json`` (every number: per controller, per world, per step),
``normalized_cost.csv`` (per step mean and s.e.), ``summary.csv``, ``results.md`` (the table,
beside LPAC's published ratios) and ``normalized_cost.png``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from coverage_env.cli import nonnegative_int, output_folder, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import sha256_file, write_json_atomic
from coverage_env.seeds import LARGE_TEST
from coverage_env.sim import CoverageSim
from policies import CentralizedCVT, ClairvoyantCVT, DecentralizedCVT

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
#: environments (the independent reproduction of LPAC quoted in issue 14 of this project).
PUBLISHED = {"LPAC": 1.98, "DecentralizedCVT": 2.59, "CentralizedCVT": 2.52}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--worlds", type=positive_int, default=100, help="worlds in the test set (default 100)")
    parser.add_argument("--first-seed", type=nonnegative_int, default=FIRST_TEST_SEED, help="seed of the first world")
    parser.add_argument("--steps", type=positive_int, default=None, help="episode length (default: the task's 600)")
    parser.add_argument("--params", choices=sorted(VARIANTS), default="parameters",
                        help="'parameters': CoverageControl's Parameters() (the registered task, default); "
                             "'lpac': LPAC's released evaluation parameters (sigma 40-60, 1 unit per step)")
    parser.add_argument("--batch", type=positive_int, default=10, help="worlds stepped together (default 10)")
    parser.add_argument("--test-set", type=output_folder, default=None,
                        help="test-set folder (default OUT/test_set); written if missing, verified if present")
    parser.add_argument("--controllers", nargs="+", choices=sorted(CONTROLLERS), default=list(CONTROLLERS),
                        help="controllers to run (the clairvoyant is always run: it is the normalizer)")
    parser.add_argument("--out", type=output_folder, default=Path("runs/coveragecontrol"), help="output folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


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


def run_controller(name: str, config: CoverageConfig, worlds: dict[str, np.ndarray], batch: int,
                   progress: bool) -> np.ndarray:
    """(W, T + 1) CoverageControl costs of controller `name` on every world (t = 0 .. T)."""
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
        policy = CONTROLLERS[name]()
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
    config = CoverageConfig.coveragecontrol(**VARIANTS[args.params])
    if args.steps is not None:
        config = config.replace(max_cycles=args.steps)
    seeds = list(range(args.first_seed, args.first_seed + args.worlds))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    test_set = Path(args.test_set) if args.test_set is not None else out / "test_set"
    started = time.perf_counter()
    generation_config = config.replace(max_cycles=CoverageConfig.coveragecontrol().max_cycles)  # one test set per variant
    if not (test_set / "manifest.json").exists():
        write_test_set(test_set, generation_config, seeds)
    worlds = load_test_set(test_set, generation_config, seeds)
    names = ["ClairvoyantCVT"] + [n for n in args.controllers if n != "ClairvoyantCVT"]
    costs, seconds = {}, {}
    for name in names:
        begin = time.perf_counter()
        costs[name] = run_controller(name, config, worlds, args.batch, not args.no_progress)
        seconds[name] = time.perf_counter() - begin
    results = summarize(costs, config, seeds, test_set, seconds, time.perf_counter() - started)
    results["params"] = args.params
    write_outputs(results, costs, out)
    print((out / "results.md").read_text())
    return results


def summarize(costs: dict[str, np.ndarray], config: CoverageConfig, seeds: list[int], test_set: Path,
              seconds: dict[str, float], total_seconds: float) -> dict[str, Any]:
    clairvoyant = costs["ClairvoyantCVT"]
    summary = {}
    for name, cost in costs.items():
        ratio = cost.mean(axis=1) / clairvoyant.mean(axis=1)  # per world: mean over the horizon ÷ clairvoyant's
        final = cost[:, -1] / clairvoyant[:, -1]
        initial = cost[:, -1] / cost[:, 0]
        summary[name] = {
            "horizon_ratio_mean": float(ratio.mean()), "horizon_ratio_se": float(mean_se(ratio)[1]),
            "final_ratio_mean": float(final.mean()), "final_ratio_se": float(mean_se(final)[1]),
            "final_over_initial_mean": float(initial.mean()), "final_over_initial_se": float(mean_se(initial)[1]),
            "seconds": seconds[name], "published_horizon_ratio": PUBLISHED.get(name),
        }
    return {"task": "coverage_env/CoverageControl-v0", "config": config.to_json(), "seeds": seeds,
            "worlds": len(seeds), "steps": config.max_cycles, "test_set": str(test_set),
            "test_set_sha256": json.loads((test_set / "manifest.json").read_text())["worlds_sha256"],
            "summary": summary, "published": PUBLISHED, "seconds": total_seconds,
            "costs": {name: cost.tolist() for name, cost in costs.items()}}


def write_outputs(results: dict[str, Any], costs: dict[str, np.ndarray], out: Path) -> None:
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
    lines = [
        f"# CVT baselines on coverage_env/CoverageControl-v0 ({results['worlds']} worlds, {results['steps']} steps, "
        f"params: {results.get('params', 'parameters')})",
        "",
        f"Config: σ {results['config']['sigma_range']}, speed {results['config']['max_speed']} per step "
        "(see `benchmarks.coveragecontrol.VARIANTS`).",
        "",
        f"Test set: `{results['test_set']}` (worlds.npz sha256 `{results['test_set_sha256'][:16]}…`), seeds "
        f"{results['seeds'][0]} .. {results['seeds'][-1]}. Run time {results['seconds']:.0f} s.",
        "",
        "| controller | mean cost over horizon ÷ clairvoyant | final cost ÷ clairvoyant | final ÷ initial cost | "
        "published (horizon ÷ clairvoyant) | run time (s) |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in summary.items():
        published = row["published_horizon_ratio"]
        lines.append(
            f"| {name} | {row['horizon_ratio_mean']:.3f} ± {row['horizon_ratio_se']:.3f} | "
            f"{row['final_ratio_mean']:.3f} ± {row['final_ratio_se']:.3f} | "
            f"{row['final_over_initial_mean']:.3f} ± {row['final_over_initial_se']:.3f} | "
            f"{'—' if published is None else published} | {row['seconds']:.0f} |")
    lines.append(f"| LPAC (not run here) | — | — | — | {PUBLISHED['LPAC']} | — |")
    lines += ["", "Mean ± standard error over worlds. Published ratios: the independent reproduction of LPAC "
              "(Agarwal et al., 2024) on CoverageControl's released environments quoted in issue 14; these worlds "
              "are ours (same generation parameters, our seeds), so the comparison is of the protocol, not the "
              "same worlds. Costs are CoverageControl's GetObjectiveValue (raster max scaled to 1)."]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    _plot(costs, out / "normalized_cost.png")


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
