"""The experiments: `exp1`, `exp2`, `exp3`, `exp4` and `qualitative`, each a function of the run's
`Context` that writes its folder and returns the numbers of its ``experiment.json``; `RUNNERS`
names them in the order ``all`` runs them."""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from tqdm.auto import tqdm

from benchmarks import figures
from benchmarks.baselines import write_results
from benchmarks.experiments.context import Context
from benchmarks.main import CHECKPOINTS, without_communication
from benchmarks.models import ResolvedModel
from benchmarks.swarm import swarm_config
from coverage_env.domain import Domain, l_shaped_room
from coverage_env.files import write_json_atomic
from policies import LloydPolicy
from policies.rollout import rollout

RADII = (1.0, 2.0, 3.0, 4.0)
TEAM_SIZES = (5, 10, 20, 30)

#: The paper's numbers (Sec. V), for the report.
PAPER = {
    "exp1": {"Lloyd": -65.2, "GNN (K=2)": -14.3, "Expert": "> -1", "peaks": {"Lloyd": 0.45, "GNN (K=2)": 0.65}},
    "exp2": "K2 > K1 > K0 ≳ Lloyd; K2 with communication ablated well below K2 (Fig. 6, no numbers given)",
    "exp3": "at least 12 of 16 cells beat Lloyd; advantage highest in the train conditions (Fig. 8 left)",
    "exp4": "all 16 cells beat Lloyd; best in the train conditions (Fig. 8 right)",
}


#: The shipped PPO fine-tunings of the K = 2 models (the paper's input; with area offsets), added
#: to exp1 and exp2 as rows of their own: row name -> checkpoint name.
FINE_TUNED = {name: CHECKPOINTS[name] for name in ("GNN (K=2, RL)", "GNN (K=2, area offsets, RL)")}


def _fine_tuned(ctx: Context) -> dict[str, ResolvedModel]:
    """The shipped `FINE_TUNED` models by row name, if this run uses shipped models; a model not
    trained for the run's config is left out."""
    if not ctx.models.use_shipped:
        return {}
    resolved = {name: ctx.models.shipped(dataclasses.replace(ctx.spec(ctx.base, 2), shipped=checkpoint))[0]
                for name, checkpoint in FINE_TUNED.items()}
    return {name: model for name, model in resolved.items() if model is not None}


def exp1(ctx: Context) -> dict:
    """Experiment 1: Lloyd vs GNN (K = 2) vs expert on the paper config."""
    folder = ctx.folder("exp1")
    model = ctx.model(ctx.base, 2)
    expert, expert_id = ctx.expert()
    results = {
        "Lloyd": ctx.evaluate(folder, "Lloyd", LloydPolicy(), "lloyd", ctx.base),
        "GNN (K=2)": ctx.evaluate(folder, "GNN (K=2)", model.policy_copy(), model.identity, ctx.base),
    }
    for name, fine_tuned in _fine_tuned(ctx).items():
        results[name] = ctx.evaluate(folder, name, fine_tuned.policy_copy(), fine_tuned.identity, ctx.base)
    results["Expert"] = ctx.evaluate(folder, "Expert", expert, expert_id, ctx.base)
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
    for name, fine_tuned in _fine_tuned(ctx).items():
        results[name] = ctx.evaluate(folder, name, fine_tuned.policy_copy(), fine_tuned.identity, ctx.base)
        silent = without_communication(name)
        results[silent] = ctx.evaluate(folder, silent, fine_tuned.policy_copy(communication=False),
                                       fine_tuned.identity + ":no-communication", ctx.base)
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
                     "Experiment 3: transfer to other sensing radii", "r",
                     lambda r: swarm_config(ctx.mode.scale_up, ctx.base.replace(sensing_radius=r)))


def exp4(ctx: Context) -> dict:
    """Experiment 4: scaling to other team sizes."""
    return _transfer(ctx, "exp4", "n_robots", TEAM_SIZES, lambda n: f"{n:d}", "team size N (robots)",
                     "Experiment 4: scaling to other team sizes", "N", lambda n: swarm_config(ctx.mode.scale_up, ctx.base))


def _transfer(ctx: Context, name: str, field: str, values: tuple, label: Callable[[Any], str], quantity: str,
              title: str, symbol: str, scale_up: Callable[[Any], Any]) -> dict:
    """Train one K = 2 model per value of `field`, test every model on every value (and Lloyd),
    and every model on its scale-up world ``scale_up(value)`` (`_scale_up`).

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
    scaled = _scale_up(ctx, folder, name, {v: (models[v], scale_up(v)) for v in values}, symbol, label)
    data = {
        "experiment": name, "mode": ctx.mode.name, "trials": ctx.trials, "field": field, "values": list(values),
        "base_config": ctx.base.to_json(),
        "matrix_rows": f"train {field}", "matrix_columns": f"test {field}",
        **{f"{key}_advantage" if key in ("mean", "median") else key: table[key] for key in keys},
        "checks": checks,
        "models": {f"{symbol}={label(v)}": models[v].describe() for v in values},
        "scale_up": scaled,
        "paper": PAPER[name],
        "figures": ["advantage_heatmap.png"],
    }
    write_json_atomic(folder / "experiment.json", data)
    print(f"{name}: {checks['cells_beating_lloyd']}/{n * n} cells beat Lloyd; diagonal best in "
          f"{checks['diagonal_best_in_row']}/{n} rows, {checks['diagonal_best_in_column']}/{n} columns; "
          f"scale-up to N={ctx.mode.scale_up}: {sum(row['mean_advantage'] > 0 for row in scaled['rows'])}"
          f"/{len(scaled['rows'])} models beat Lloyd ({scaled['trials']} trials each)")
    return data


def _scale_up(ctx: Context, folder: Path, name: str, cases: dict[Any, tuple[ResolvedModel, Any]], symbol: str,
              label: Callable[[Any], str]) -> dict:
    """The scale-up case: each model (of train value v) and Lloyd on the world ``cases[v][1]``
    (the base world scaled to `Mode.scale_up` robots at constant density), on the first tenth of
    the trials (at least 2); the mean final reward advantage over Lloyd per model, with the
    seconds each evaluation took, also in ``scale_up.csv``."""
    seeds = ctx.seeds[:max(2, ctx.trials // 10)]
    lloyd, rows = {}, []
    for v, (model, config) in tqdm(cases.items(), desc=f"{name} scale-up", unit="model", disable=not ctx.progress):
        test = f"N{config.n_robots}_r{config.sensing_radius:g}"
        if test not in lloyd:
            tick = time.perf_counter()
            lloyd[test] = (ctx.evaluate(folder, f"Lloyd_scale-up_{test}", LloydPolicy(), "lloyd", config, seeds),
                           time.perf_counter() - tick)
        tick = time.perf_counter()
        result = ctx.evaluate(folder, f"GNN_train-{symbol}{label(v)}_scale-up_{test}",
                              model.policy_copy(action_gain=1.0), model.identity, config, seeds)
        seconds = time.perf_counter() - tick
        stats = _stats(result.final_rewards - lloyd[test][0].final_rewards)
        rows.append({"train": label(v), "world": [config.width, config.length], "n_robots": config.n_robots,
                     "n_peaks": config.n_peaks, "sensing_radius": config.sensing_radius,
                     "mean_advantage": stats["mean"], "stderr": stats["stderr"], "win_rate": stats["win_rate"],
                     "gnn_mean": float(result.final_rewards.mean()),
                     "lloyd_mean": float(lloyd[test][0].final_rewards.mean()),
                     "gnn_seconds": round(seconds, 1), "lloyd_seconds": round(lloyd[test][1], 1)})
    with open(folder / "scale_up.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return {"n_robots": ctx.mode.scale_up, "trials": len(seeds), "seeds": seeds, "rows": rows}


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
        lloyd = rollout(LloydPolicy(), config, seeds, record=("positions", "reward", "density", "means"))
        gnn = rollout(model.policy_copy(), config, seeds, record=("positions", "reward"))
        lloyd_path, lloyd_j, gnn_path, gnn_j = lloyd["positions"], lloyd["reward"], gnn["positions"], gnn["reward"]
        domain = Domain.from_config(config)
        advantage = gnn_j[:, -1] - lloyd_j[:, -1]
        pick = int(np.argsort(advantage, kind="stable")[len(seeds) // 2])  # the median episode, not the best
        scene = {
            "title": title, "density": lloyd["density"][pick], "mask": domain.mask, "bounds": domain.bounds,
            "outline": domain.outline, "means": lloyd["means"][pick], "sensing_radius": config.sensing_radius,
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


RUNNERS: dict[str, Callable[[Context], dict]] = {
    "exp1": exp1, "exp2": exp2, "exp3": exp3, "exp4": exp4, "qualitative": qualitative,
}
EXPERIMENTS = tuple(RUNNERS)
