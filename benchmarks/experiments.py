"""The paper's experiments (Sec. V): exp1-exp4, qualitative, all (`COMMAND --help` says which).

`python -m benchmarks exp1|exp2|exp3|exp4|qualitative|all [--quick] [--out DIR] [--models DIR]`.

===============  =========================================================================================
command          what it reproduces (Gosrich et al., ICRA 2022)
===============  =========================================================================================
``exp1``         Exp. 1: Lloyd vs the K = 2 GNN vs the clairvoyant expert, N = 10, r = 2: mean and median
                 final J, reward advantage vs time (Fig. 4 left), peaks covered (Fig. 4 right), histogram
                 of the final J (Fig. 5). Paper: Lloyd -65.2, GNN -14.3, expert > -1; peaks 45 % vs 65 %.
``exp2``         Exp. 2: GNNs with K = 0, 1, 2 hops, the K = 2 GNN with communication removed at test time,
                 and Lloyd: J vs time (Fig. 6). Paper: K2 > K1 > K0 ≳ Lloyd; ablated K2 well below K2.
``exp3``         Exp. 3: four GNNs trained with r ∈ {1, 2, 3, 4}, each tested on all four radii: heatmap of
                 the mean final reward advantage over Lloyd in the same test conditions (Fig. 8 left).
                 Paper: at least 12 of 16 cells beat Lloyd, best in the train conditions.
``exp4``         Exp. 4: the same with N ∈ {5, 10, 20, 30} robots (Fig. 8 right). Paper: all 16 beat Lloyd.
``qualitative``  Fig. 7: Lloyd (dashed) vs GNN (solid) paths over the density in the training setting, with
                 N = 20 and m = 3 peaks, in a 20 x 20 square and in the non-convex L-shaped room; and one
                 episode of each controller as a GIF.
``all``          all of the above, in that order, sharing models.
===============  =========================================================================================

Options (every command): ``--out DIR`` (one folder per run; default ``runs/experiments`` or
``runs/experiments-quick``), ``--models DIR`` (model cache, default ``runs/models``), ``--quick``,
``--trials N``, ``--first-seed S`` (evaluation seeds S .. S + N - 1, default 10 000, the seeds of
``benchmarks main``), ``--no-shipped`` (train the N = 10, r = 2 models too instead of using the
shipped checkpoints), ``--train-episodes`` / ``--epochs`` (override the mode's training sizes),
``--workers`` (data-generation processes), ``--no-progress``.

``--tiny`` (hidden from ``--help``; for CI and `tests/test_experiments.py`): 2 trials of 6 steps,
datasets of 4 expert episodes (expert M = 2), 1 epoch; it never uses the shipped checkpoints (their
env config has T = 64), so every model, K = 0, 1, 2 included, is trained into ``--models``. The
numbers it prints mean nothing; it checks that every figure and table is produced.

Sizes of the modes (``TrainingSizes`` of every model that is trained; evaluation seeds are shared
by all controllers, so every comparison is on identical starts and densities):

==========================  ================  ================  =======================
quantity                    full (default)    ``--quick``       ``--tiny``
==========================  ================  ================  =======================
trials per controller/cell  100               20                2
episode length T            64                64                6
expert episodes per model   2000              120               4
expert restarts M (data)    16                8                 2 (20 Lloyd iterations)
BC epochs / batch / lr      40 / 256 / 1e-3   12 / 256 / 1e-3   1 / 32 / 1e-3
qualitative candidates      10                5                 2
models trained (at most)    9                 9                 9
==========================  ================  ================  =======================

Time on a 2-core machine (estimates from measured per-episode and per-sample costs, not from a
whole run): ``all --quick`` about 6 minutes, the full ``all`` about 1.5 to 2 hours when all nine
models must be trained (about 1.3 hours with the shipped K = 0, 1, 2 models), dominated by the
expert datasets of N = 20 and N = 30; ``all --tiny`` takes about 20 seconds.

Which models: exp1, exp2's K = 2, exp3's r = 2 row and exp4's N = 10 row are one and the same model:
the shipped ``paper-k2`` (``GNNPolicy.pretrained``) when its recorded env config is the paper config,
otherwise a K = 2 model trained through ``imitation`` at the mode's sizes and cached; exp2's K = 0
and K = 1 likewise (``paper-k0``, ``paper-k1``). The other six models of exp3/exp4 are always
trained (see `benchmarks.models`). exp1, exp2 and the qualitative figures drive each model with its
own action gain (the shipped models' selected one, 1 for a trained one); exp3 and exp4 drive every
model with gain 1, so that their rows compare like with like. Training datasets use seeds 0 .., the evaluations
``--first-seed`` .., and the runner refuses overlapping ranges. The expert used for evaluation has
M = 16 restarts (2 in tiny mode). Every GNN has the paper's architecture (L = 2, λ = 64, MLP 32) and
`GNNConfig`'s fixed input scaling, whatever the training N and r.

Resuming: models are cached in ``--models`` keyed by their training config, and every evaluation
(controller x test config x seeds) is cached as JSON under ``OUT/<experiment>/evaluations/``, so a
rerun with the same ``--out`` skips what is done. Outputs, per experiment folder ``OUT/<exp>/``:
PNG figures, ``experiment.json`` (every number of the experiment and the models used), CSVs, and
for exp1/exp2 the standard ``summary.json``, ``final.csv``, ``per_step.csv``, ``episodes.json`` of
`benchmarks.baselines.write_results`; ``OUT/results.md`` puts our numbers next to the paper's and
``OUT/run.json`` records the mode, sizes, models and timings.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
from tqdm.auto import tqdm

from benchmarks import figures
from benchmarks.baselines import write_results
from benchmarks.evaluate import Evaluation, evaluate, trajectories
from benchmarks.models import ModelCache, ModelSpec, ResolvedModel, TrainingSizes
from coverage_env.cli import nonnegative_int, output_folder, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.domain import l_shaped_room
from coverage_env.files import write_json_atomic
from coverage_env.seeds import TEST, check_disjoint
from policies import ExpertPolicy, LloydPolicy

EXPERIMENTS = ("exp1", "exp2", "exp3", "exp4", "qualitative")
RADII = (1.0, 2.0, 3.0, 4.0)
TEAM_SIZES = (5, 10, 20, 30)

#: The paper's numbers (Sec. V), for the report.
PAPER = {
    "exp1": {"Lloyd": -65.2, "GNN (K=2)": -14.3, "Expert": "> -1", "peaks": {"Lloyd": 0.45, "GNN (K=2)": 0.65}},
    "exp2": "K2 > K1 > K0 ≳ Lloyd; K2 with communication ablated well below K2 (Fig. 6, no numbers given)",
    "exp3": "at least 12 of 16 cells beat Lloyd; advantage highest in the train conditions (Fig. 8 left)",
    "exp4": "all 16 cells beat Lloyd; best in the train conditions (Fig. 8 right)",
}


# ------------------------------------------------------------------------------------------ modes
@dataclass(frozen=True)
class Mode:
    """Sizes of one run (see the module docstring's table)."""

    name: str
    trials: int
    sizes: TrainingSizes
    max_cycles: int | None = None
    """Episode length override (None: the paper's T = 64)."""
    candidates: int = 10
    """Episodes considered per qualitative scene (the one of median reward advantage is drawn)."""
    expert: tuple[tuple[str, Any], ...] = (("n_runs", 16),)
    """`ExpertPolicy` keyword arguments of the evaluated expert."""
    use_shipped: bool = True


MODES = {
    "full": Mode("full", 100, TrainingSizes(episodes=2000, epochs=40, batch_size=256, lr=1e-3, expert_runs=16)),
    "quick": Mode("quick", 20, TrainingSizes(episodes=120, epochs=12, batch_size=256, lr=1e-3, expert_runs=8),
                  candidates=5),
    "tiny": Mode("tiny", 2, TrainingSizes(episodes=4, shard_size=4, epochs=1, batch_size=32, lr=1e-3, expert_runs=2,
                                          expert_iterations=20, workers=1),
                 max_cycles=6, candidates=2, expert=(("n_runs", 2), ("max_iterations", 20)), use_shipped=False),
}


# ---------------------------------------------------------------------------------------- context
class Context:
    """What every experiment of one run shares: sizes, seeds, output folder and the model cache."""

    def __init__(self, mode: Mode, out: Path, models: ModelCache, trials: int, first_seed: int, progress: bool):
        self.mode, self.out, self.models = mode, out, models
        self.trials, self.first_seed, self.progress = trials, first_seed, progress
        self.base = CoverageConfig() if mode.max_cycles is None else CoverageConfig(max_cycles=mode.max_cycles)
        self.seeds = list(range(first_seed, first_seed + trials))

    def spec(self, env: CoverageConfig, k_hops: int = 2) -> ModelSpec:
        """The model of K hops trained in `env`; the paper-config ones may come from the shipped set."""
        shipped = f"paper-k{k_hops}" if _same_config(env, self.base) else None
        return ModelSpec(env=env, k_hops=k_hops, sizes=self.mode.sizes, shipped=shipped)

    def model(self, env: CoverageConfig, k_hops: int = 2) -> ResolvedModel:
        return self.models.resolve(self.spec(env, k_hops))

    def expert(self) -> tuple[ExpertPolicy, str]:
        kwargs = dict(self.mode.expert)
        return ExpertPolicy(**kwargs), "expert:" + json.dumps(kwargs, sort_keys=True)

    def folder(self, experiment: str) -> Path:
        folder = self.out / experiment
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def evaluate(self, folder: Path, name: str, policy: Any, identity: str, config: CoverageConfig,
                 seeds: list[int] | None = None) -> Evaluation:
        """`benchmarks.evaluate.evaluate`, cached as ``folder/evaluations/{name}.json``; the cache
        key holds `identity`, the policy's action gain (if it has one), the config and the seeds."""
        seeds = self.seeds if seeds is None else seeds
        path = folder / "evaluations" / f"{_slug(name)}.json"
        key = json.loads(json.dumps({"policy": identity, "action_gain": getattr(policy, "action_gain", None),
                                     "config": config.to_json(), "seeds": seeds}))
        if path.exists():
            try:
                stored = json.loads(path.read_text())
            except json.JSONDecodeError:
                stored = {}
            if stored.get("key") == key:
                return Evaluation(np.asarray(stored["seeds"], dtype=np.int64), np.asarray(stored["rewards"], float),
                                  np.asarray(stored["peaks"], float))
        result = evaluate(policy, config, seeds, progress=name if self.progress else False)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, {"key": key, **result.to_json()}, indent=None)
        return result


def _same_config(a: CoverageConfig, b: CoverageConfig) -> bool:
    return json.dumps(a.to_json(), sort_keys=True) == json.dumps(b.to_json(), sort_keys=True)


def _slug(name: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in name.replace("=", ""))
    return "_".join(part for part in keep.split("_") if part)


# ------------------------------------------------------------------------------------ experiments
def exp1(ctx: Context) -> dict:
    """Experiment 1: Lloyd vs GNN (K = 2) vs expert on the paper config."""
    folder = ctx.folder("exp1")
    model = ctx.model(ctx.base, 2)
    expert, expert_id = ctx.expert()
    results = {
        "Lloyd": ctx.evaluate(folder, "Lloyd", LloydPolicy(), "lloyd", ctx.base),
        "GNN (K=2)": ctx.evaluate(folder, "GNN (K=2)", model.policy_copy(), model.identity, ctx.base),
        "Expert": ctx.evaluate(folder, "Expert", expert, expert_id, ctx.base),
    }
    title = f"Experiment 1: N={ctx.base.n_robots}, r={ctx.base.sensing_radius:g}, {ctx.trials} trials"
    write_results(results, folder, title)
    figures.reward_advantage(results["Lloyd"], results["GNN (K=2)"], results["Expert"],
                             folder / "reward_advantage.png", title)
    figures.final_histogram(results, folder / "final_reward_histogram.png",
                            f"Experiment 1: final coverage reward at t={ctx.base.max_cycles}, {ctx.trials} trials")
    advantage = results["GNN (K=2)"].rewards - results["Lloyd"].rewards
    _write_advantage_csv(folder / "advantage_per_step.csv", advantage)
    summary = {name: result.summary() for name, result in results.items()}
    data = {
        "experiment": "exp1", "mode": ctx.mode.name, "trials": ctx.trials, "config": ctx.base.to_json(),
        "summary": summary,
        "final_advantage": _stats(advantage[:, -1]),
        "models": {"GNN (K=2)": model.describe()},
        "paper": PAPER["exp1"],
        "figures": ["reward_advantage.png", "final_reward_histogram.png", "reward_vs_time.png"],
    }
    write_json_atomic(folder / "experiment.json", data)
    return data


def exp2(ctx: Context) -> dict:
    """Experiment 2: the role of communication (K = 0, 1, 2 and the ablated K = 2)."""
    folder = ctx.folder("exp2")
    models = {k: ctx.model(ctx.base, k) for k in (0, 1, 2)}
    results = {"Lloyd": ctx.evaluate(folder, "Lloyd", LloydPolicy(), "lloyd", ctx.base)}
    for k in (0, 1, 2):
        results[f"GNN (K={k})"] = ctx.evaluate(folder, f"GNN (K={k})", models[k].policy_copy(), models[k].identity,
                                               ctx.base)
    ablated = "GNN (K=2, no communication)"
    results[ablated] = ctx.evaluate(folder, ablated, models[2].policy_copy(communication=False),
                                    models[2].identity + ":no-communication", ctx.base)
    title = f"Experiment 2: communication, N={ctx.base.n_robots}, r={ctx.base.sensing_radius:g}, {ctx.trials} trials"
    write_results(results, folder, title)
    figures.communication(results, folder / "communication.png", title)
    mean = {name: float(result.final_rewards.mean()) for name, result in results.items()}
    checks = {
        "K2 > K1": mean["GNN (K=2)"] > mean["GNN (K=1)"],
        "K1 > K0": mean["GNN (K=1)"] > mean["GNN (K=0)"],
        "K0 >= Lloyd": mean["GNN (K=0)"] >= mean["Lloyd"],
        "ablated K2 < K2": mean[ablated] < mean["GNN (K=2)"],
    }
    data = {
        "experiment": "exp2", "mode": ctx.mode.name, "trials": ctx.trials, "config": ctx.base.to_json(),
        "summary": {name: result.summary() for name, result in results.items()},
        "advantage_over_lloyd": {name: _stats(result.final_rewards - results["Lloyd"].final_rewards)
                                 for name, result in results.items() if name != "Lloyd"},
        "checks": checks,
        "models": {f"GNN (K={k})": models[k].describe() for k in (0, 1, 2)},
        "paper": PAPER["exp2"],
        "figures": ["communication.png", "reward_vs_time.png"],
    }
    write_json_atomic(folder / "experiment.json", data)
    return data


def exp3(ctx: Context) -> dict:
    """Experiment 3: transfer across sensing radii."""
    return _transfer(ctx, "exp3", "sensing_radius", RADII, lambda r: f"{r:g}", "sensing radius r (units)",
                     "Experiment 3: transfer to other sensing radii", "r")


def exp4(ctx: Context) -> dict:
    """Experiment 4: scaling to other team sizes."""
    return _transfer(ctx, "exp4", "n_robots", TEAM_SIZES, lambda n: f"{n:d}", "team size N (robots)",
                     "Experiment 4: scaling to other team sizes", "N")


def _transfer(ctx: Context, name: str, field: str, values: tuple, label: Callable[[Any], str], quantity: str,
              title: str, symbol: str) -> dict:
    """Train one K = 2 model per value of `field`, test every model on every value (and Lloyd).

    Every model drives with its raw outputs (action gain 1): only the shipped models have a gain
    selected for them, and a gain on one row alone would tilt the comparison."""
    folder = ctx.folder(name)
    configs = {v: ctx.base.replace(**{field: v}) for v in values}
    models = {}
    for v in tqdm(values, desc=f"{name} models", unit="model", disable=not ctx.progress):
        models[v] = ctx.model(configs[v], 2)
    lloyd = {w: ctx.evaluate(folder, f"Lloyd_test-{symbol}{label(w)}", LloydPolicy(), "lloyd", configs[w])
             for w in values}
    n = len(values)
    keys = ("mean", "median", "stderr", "win_rate", "gnn_mean", "lloyd_mean")
    table = {key: np.full((n, n), np.nan) for key in keys}
    cells = [(i, j) for i in range(n) for j in range(n)]
    for i, j in tqdm(cells, desc=f"{name} cells", unit="cell", disable=not ctx.progress):
        v, w = values[i], values[j]
        result = ctx.evaluate(folder, f"GNN_train-{symbol}{label(v)}_test-{symbol}{label(w)}",
                              models[v].policy_copy(action_gain=1.0), models[v].identity, configs[w])
        advantage = result.final_rewards - lloyd[w].final_rewards
        stats = _stats(advantage)
        for key in ("mean", "median", "stderr", "win_rate"):
            table[key][i, j] = stats[key]
        table["gnn_mean"][i, j] = result.final_rewards.mean()
        table["lloyd_mean"][i, j] = lloyd[w].final_rewards.mean()
    labels = [label(v) for v in values]
    figures.advantage_heatmap(table["mean"], labels, quantity, folder / "advantage_heatmap.png",
                              f"{title}\nmean final reward advantage over Lloyd, {ctx.trials} trials per cell",
                              stderr=table["stderr"])
    with open(folder / "advantage.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([f"train_{field}", f"test_{field}", "mean_advantage", "median_advantage", "stderr",
                         "gnn_win_rate", "gnn_mean_final_reward", "lloyd_mean_final_reward", "trials"])
        for i, j in cells:
            writer.writerow([labels[i], labels[j]] + [f"{table[key][i, j]:.6f}" for key in keys] + [ctx.trials])
    mean = table["mean"]
    checks = {
        "cells_beating_lloyd": int((mean > 0).sum()),
        "cells": n * n,
        "diagonal_best_in_row": int(sum(mean[i, i] >= mean[i].max() for i in range(n))),
        "diagonal_best_in_column": int(sum(mean[j, j] >= mean[:, j].max() for j in range(n))),
    }
    data = {
        "experiment": name, "mode": ctx.mode.name, "trials": ctx.trials, "field": field, "values": list(values),
        "base_config": ctx.base.to_json(),
        "matrix_rows": f"train {field}", "matrix_columns": f"test {field}",
        **{f"{key}_advantage" if key in ("mean", "median") else key: table[key] for key in keys},
        "checks": checks,
        "models": {f"{symbol}={label(v)}": models[v].describe() for v in values},
        "paper": PAPER[name],
        "figures": ["advantage_heatmap.png"],
    }
    write_json_atomic(folder / "experiment.json", data)
    print(f"{name}: {checks['cells_beating_lloyd']}/{n * n} cells beat Lloyd; diagonal best in "
          f"{checks['diagonal_best_in_row']}/{n} rows, {checks['diagonal_best_in_column']}/{n} columns")
    return data


def qualitative(ctx: Context) -> dict:
    """Fig. 7: Lloyd vs GNN paths in four settings, and one episode of each as a GIF."""
    folder = ctx.folder("qualitative")
    model = ctx.model(ctx.base, 2)
    base = ctx.base
    scenes = [
        ("training", f"(a) training setting: 8 x 40, N={base.n_robots}, m={base.n_peaks}", base),
        ("n20_m3", "(b) more robots, fewer peaks: 8 x 40, N=20, m=3", base.replace(n_robots=20, n_peaks=3)),
        ("square20", f"(c) another size and shape: 20 x 20, N={base.n_robots}", base.replace(width=20.0, length=20.0)),
        ("l_room", f"(d) non-convex L-shaped room (20 x 20), N={base.n_robots}",
         base.replace(width=20.0, length=20.0, domain=l_shaped_room())),
    ]
    seeds = list(range(ctx.first_seed, ctx.first_seed + ctx.mode.candidates))
    drawn, record = [], {}
    for name, title, config in tqdm(scenes, desc="qualitative scenes", unit="scene", disable=not ctx.progress):
        lloyd_path, lloyd_j, sim = trajectories(LloydPolicy(), config, seeds)
        gnn_path, gnn_j, _ = trajectories(model.policy_copy(), config, seeds)
        advantage = gnn_j[:, -1] - lloyd_j[:, -1]
        pick = int(np.argsort(advantage, kind="stable")[len(seeds) // 2])  # the median episode, not the best
        scene = {
            "title": title, "density": sim.density[pick], "mask": sim.domain.mask, "bounds": sim.domain.bounds,
            "outline": sim.domain.outline, "means": sim.means[pick], "sensing_radius": config.sensing_radius,
            "lloyd": lloyd_path[pick], "gnn": gnn_path[pick],
            "lloyd_final": float(lloyd_j[pick, -1]), "gnn_final": float(gnn_j[pick, -1]),
        }
        figures.trajectories(scene, folder / f"trajectories_{name}.png")
        drawn.append(scene)
        record[name] = {
            "title": title, "config": config.to_json(), "candidate_seeds": seeds, "seed": seeds[pick],
            "candidate_final_advantage": advantage, "lloyd_final": scene["lloyd_final"],
            "gnn_final": scene["gnn_final"], "lloyd_path": lloyd_path[pick], "gnn_path": gnn_path[pick],
        }
    figures.trajectory_panel(drawn, folder / "trajectories.png",
                             "Lloyd (dashed) vs GNN K=2 (solid), trained only in setting (a)")
    gifs = _episode_gifs(ctx, folder, model, record["training"]["seed"])
    data = {
        "experiment": "qualitative", "mode": ctx.mode.name, "rule": "per scene, the candidate episode of median "
        "final reward advantage GNN - Lloyd is drawn (not the best one)",
        "scenes": record, "models": {"GNN (K=2)": model.describe()},
        "figures": ["trajectories.png"] + [f"trajectories_{name}.png" for name, _, _ in scenes] + gifs,
    }
    write_json_atomic(folder / "experiment.json", data)
    return data


def _episode_gifs(ctx: Context, folder: Path, model: ResolvedModel, seed: int) -> list[str]:
    """One episode of the training setting, GNN and Lloyd, as GIFs (`coverage_env.rendering`)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from coverage_env.env import CoverageEnv
    from coverage_env.rendering import record_episode

    written = []
    for name, policy in (("gnn", model.policy_copy()), ("lloyd", LloydPolicy())):
        env = CoverageEnv(render_mode="rgb_array", config=ctx.base)
        path = folder / f"episode_{name}.gif"
        record_episode(env, policy, str(path), seed=seed)
        env.close()
        written.append(path.name)
    return written


# ----------------------------------------------------------------------------------------- helpers
def _stats(values: np.ndarray) -> dict[str, float]:
    values = np.asarray(values, dtype=float)
    stderr = float(values.std(ddof=1) / math.sqrt(len(values))) if len(values) > 1 else float("nan")
    return {"mean": float(values.mean()), "median": float(np.median(values)), "stderr": stderr,
            "win_rate": float((values > 0).mean()), "q10": float(np.quantile(values, 0.1)),
            "q90": float(np.quantile(values, 0.9))}


def _write_advantage_csv(path: Path, advantage: np.ndarray) -> None:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "mean_advantage", "median_advantage", "q10", "q25", "q75", "q90"])
        for t in range(advantage.shape[1]):
            column = advantage[:, t]
            writer.writerow([t] + [f"{v:.6f}" for v in (column.mean(), np.median(column), *np.quantile(
                column, [0.1, 0.25, 0.75, 0.9]))])


# ------------------------------------------------------------------------------------------ report
def write_report(out: Path) -> Path:
    """``OUT/results.md``: our numbers next to the paper's, for every experiment found in `out`."""
    lines = ["# Paper experiments: our numbers next to Gosrich et al. (ICRA 2022)", ""]
    found = {}
    for name in EXPERIMENTS:
        path = out / name / "experiment.json"
        if path.exists():
            found[name] = json.loads(path.read_text())
    run = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    if run:
        lines += [f"Mode of the last run: **{run.get('mode')}**; each section names the mode and number of trials "
                  "it was made with. Final reward = coverage reward J at the last step (units², higher is "
                  "better). Regenerate with `python -m benchmarks all --out DIR`.", ""]
    if "exp1" in found:
        data = found["exp1"]
        paper = data["paper"]
        lines += [f"## Experiment 1: Lloyd vs GNN vs expert ({data['mode']} mode, {data['trials']} trials)", "",
                  "| controller | mean final J | median final J | paper mean final J | peaks covered | paper peaks |",
                  "|---|---:|---:|---:|---:|---:|"]
        for name, row in data["summary"].items():
            paper_peaks = paper["peaks"].get(name)
            lines.append(f"| {name} | {row['mean_final_reward']:.1f} | {row['median_final_reward']:.1f} | "
                         f"{paper[name]} | {100 * row['mean_final_peaks_covered']:.0f} % | "
                         f"{'' if paper_peaks is None else f'{100 * paper_peaks:.0f} %'} |")
        adv = data["final_advantage"]
        lines += ["", f"Final reward advantage GNN − Lloyd: mean {adv['mean']:.1f} ± {adv['stderr']:.1f} (s.e.), "
                  f"median {adv['median']:.1f}; GNN better in {100 * adv['win_rate']:.0f} % of trials "
                  "(paper: mean advantage 50.9). GNN model: " + _model_line(data["models"]["GNN (K=2)"]), ""]
    if "exp2" in found:
        data = found["exp2"]
        lines += [f"## Experiment 2: communication ({data['mode']} mode, {data['trials']} trials)", "",
                  "| controller | mean final J | median final J | mean advantage over Lloyd |", "|---|---:|---:|---:|"]
        for name, row in data["summary"].items():
            adv = data["advantage_over_lloyd"].get(name)
            lines.append(f"| {name} | {row['mean_final_reward']:.1f} | {row['median_final_reward']:.1f} | "
                         f"{'' if adv is None else format(adv['mean'], '+.1f')} |")
        checks = ", ".join(f"{claim}: {'yes' if ok else 'no'}" for claim, ok in data["checks"].items())
        lines += ["", f"Paper: {data['paper']}.", f"Ours (means of the final J): {checks}.", ""]
    for name in ("exp3", "exp4"):
        if name not in found:
            continue
        data = found[name]
        symbol = "r" if data["field"] == "sensing_radius" else "N"
        values = [f"{v:g}" for v in data["values"]]
        heading = "transfer across sensing radii" if symbol == "r" else "scaling across team sizes"
        lines += [f"## Experiment {name[-1]}: {heading} ({data['mode']} mode, {data['trials']} trials per cell)", "",
                  "Mean final reward advantage over Lloyd (rows: train, columns: test):", "",
                  "| train \\ test | " + " | ".join(f"{symbol}={v}" for v in values) + " |",
                  "|---|" + "---:|" * len(values)]
        for i, v in enumerate(values):
            cells = [f"**{x:+.1f}**" if i == j else f"{x:+.1f}" for j, x in enumerate(data["mean_advantage"][i])]
            lines.append(f"| {symbol}={v} | " + " | ".join(cells) + " |")
        checks = data["checks"]
        lines += ["", "| claim | ours | paper |", "|---|---|---|",
                  f"| cells where the GNN beats Lloyd (mean) | {checks['cells_beating_lloyd']}/{checks['cells']} | "
                  f"{'≥ 12/16' if name == 'exp3' else '16/16'} |",
                  f"| train condition best in its column (test condition) | {checks['diagonal_best_in_column']}/"
                  f"{len(values)} | always |",
                  f"| train condition best in its row (model) | {checks['diagonal_best_in_row']}/{len(values)} | "
                  "always |", ""]
    if "qualitative" in found:
        data = found["qualitative"]
        lines += [f"## Qualitative trajectories ({data['mode']} mode)", "",
                  f"Rule: {data['rule']}. Figures: `qualitative/trajectories.png` and one PNG per scene; "
                  "`qualitative/episode_gnn.gif`, `qualitative/episode_lloyd.gif`.", "",
                  "| scene | seed | final J Lloyd | final J GNN |", "|---|---:|---:|---:|"]
        for scene in data["scenes"].values():
            lines.append(f"| {scene['title']} | {scene['seed']} | {scene['lloyd_final']:.1f} | "
                         f"{scene['gnn_final']:.1f} |")
        lines.append("")
    if run.get("models"):
        lines += ["## Models", "", "| model | source | train episodes | epochs | best val. loss | file |",
                  "|---|---|---:|---:|---:|---|"]
        for model in run["models"]:
            loss = model.get("best_val_loss")
            lines.append(f"| {model['tag']} | {model['source']} | {model.get('train_episodes')} | {model.get('epochs')} | "
                         f"{'' if loss is None else f'{loss:.4f}'} | `{model['path']}` |")
        lines.append("")
    path = out / "results.md"
    path.write_text("\n".join(lines))
    return path


def _model_line(model: Mapping) -> str:
    where = {"shipped": "the shipped checkpoint", "cache": "cached", "trained": "trained in this run"}[model["source"]]
    return f"`{model['tag']}`, {where} ({model['path']}){'; ' + model['note'] if model.get('note') else ''}."


# --------------------------------------------------------------------------------------------- CLI
RUNNERS: dict[str, Callable[[Context], dict]] = {
    "exp1": exp1, "exp2": exp2, "exp3": exp3, "exp4": exp4, "qualitative": qualitative,
}
DESCRIPTIONS = {
    "exp1": "Experiment 1: Lloyd vs GNN (K=2) vs expert, reward advantage, peaks covered, histogram",
    "exp2": "Experiment 2: GNNs with K = 0, 1, 2 hops and the communication ablation",
    "exp3": "Experiment 3: GNNs trained with r in {1,2,3,4}, tested on each (heatmap)",
    "exp4": "Experiment 4: GNNs trained with N in {5,10,20,30}, tested on each (heatmap)",
    "qualitative": "trajectory figures (paper Fig. 7) and episode GIFs",
    "all": "every paper experiment (exp1-4, qualitative), sharing models",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    command = parser.prog.split()[-1]
    parser.description = DESCRIPTIONS.get(command, __doc__.splitlines()[0]) + (
        ". See `python -m pydoc benchmarks.experiments` for the sizes of each mode.")
    parser.add_argument("--out", type=output_folder, default=None,
                        help="output folder of this run (default runs/experiments, runs/experiments-quick with --quick)")
    parser.add_argument("--models", type=output_folder, default=Path("runs/models"),
                        help="model cache folder (default runs/models)")
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="20 trials and small training sets (all: <= 10 min)")
    size.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--trials", type=positive_int, default=None,
                        help="episodes per controller and cell (default 100)")
    parser.add_argument("--first-seed", type=nonnegative_int, default=TEST.first,
                        help="seed of the first evaluation episode")
    parser.add_argument("--no-shipped", action="store_true",
                        help="train the N=10, r=2 models too instead of using the shipped checkpoints")
    parser.add_argument("--train-episodes", type=positive_int, default=None,
                        help="override the expert episodes per model")
    parser.add_argument("--epochs", type=positive_int, default=None, help="override the behaviour-cloning epochs")
    parser.add_argument("--workers", type=positive_int, default=None,
                        help="data-generation processes (default: all cores)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def context_from_args(args: argparse.Namespace) -> Context:
    mode = MODES["tiny" if args.tiny else "quick" if args.quick else "full"]
    changes = {}
    if args.train_episodes is not None:
        changes["episodes"] = args.train_episodes
    if args.epochs is not None:
        changes["epochs"] = args.epochs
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
