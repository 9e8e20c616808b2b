"""``OUT/results.md``: our numbers next to the paper's, from the ``experiment.json`` files of a run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

from benchmarks.experiments.runners import EXPERIMENTS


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
                         f"{paper.get(name, '')} | {100 * row['mean_final_peaks_covered']:.0f} % | "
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
        scaled = data.get("scale_up")
        if scaled:
            lines += [f"Scale-up: each model on the base world scaled to N = {scaled['n_robots']} at constant density "
                      f"({scaled['trials']} trials; `{name}/scale_up.csv`):", "",
                      "| model | world | N | peaks | r | GNN − Lloyd (mean ± s.e.) | GNN wins | GNN s | Lloyd s |",
                      "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
            for row in scaled["rows"]:
                lines.append(f"| {symbol}={row['train']} | {row['world'][0]:g} x {row['world'][1]:g} | {row['n_robots']} | "
                             f"{row['n_peaks']} | {row['sensing_radius']:g} | {row['mean_advantage']:+.1f} ± "
                             f"{row['stderr']:.1f} | {row['win_rate']:.0%} | {row['gnn_seconds']:g} | "
                             f"{row['lloyd_seconds']:g} |")
            lines.append("")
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

