"""The report of `python -m benchmarks coveragecontrol`: the ratios the field reports
(`summarize`) and the files of a result folder (`write_outputs`), each written atomically."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from coverage_env.files import atomic_write, write_json_atomic

#: Mean cost over the horizon divided by the clairvoyant's, on CoverageControl's released
#: environments (an independent reproduction of LPAC, Agarwal et al., 2024).
PUBLISHED = {"LPAC": 1.98, "DecentralizedCVT": 2.59, "CentralizedCVT": 2.52}


def mean_se(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error of the mean along `axis`."""
    count = values.shape[axis]
    se = values.std(axis=axis, ddof=1) / np.sqrt(count) if count > 1 else np.zeros_like(values.mean(axis=axis))
    return values.mean(axis=axis), se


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
    """normalized_cost.csv, summary.csv, results.md, normalized_cost.png and, last, results.json
    into `out`, each made in memory first and written atomically."""
    clairvoyant = costs["ClairvoyantCVT"]
    steps = clairvoyant.shape[1]
    header = ["step"]
    columns = []
    for name, cost in costs.items():
        for label, normalized in (("over_clairvoyant", cost / clairvoyant), ("over_initial", cost / cost[:, :1])):
            mean, se = mean_se(normalized)
            header += [f"{name}_{label}_mean", f"{name}_{label}_se"]
            columns += [mean, se]
    per_step = [header] + [[t] + [f"{column[t]:.6g}" for column in columns] for t in range(steps)]
    summary = results["summary"]
    keys = list(next(iter(summary.values())))
    rows = [["controller"] + keys] + [[name] + [row[k] for k in keys] for name, row in summary.items()]
    files = {"normalized_cost.csv": _csv(per_step), "summary.csv": _csv(rows),
             "results.md": results_markdown(results).encode(), "normalized_cost.png": _plot(costs)}
    for name, content in files.items():
        with atomic_write(out / name) as handle:
            handle.write(content)
    write_json_atomic(out / "results.json", results, indent=None)


def _csv(rows: list[list[Any]]) -> bytes:
    """`rows` as CSV bytes."""
    text = io.StringIO(newline="")
    csv.writer(text).writerows(rows)
    return text.getvalue().encode()


def results_markdown(results: dict[str, Any]) -> str:
    """results.md: the table of `results` and its notes."""
    return "\n".join(_markdown(results)) + "\n"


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
               f"{'' if case is None else ' and `benchmarks.coveragecontrol.transfer.TRANSFER`'}).")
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


def _plot(costs: dict[str, np.ndarray]) -> bytes:
    """normalized_cost.png."""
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
    image = io.BytesIO()
    figure.savefig(image, format="png", dpi=120)
    plt.close(figure)
    return image.getvalue()
