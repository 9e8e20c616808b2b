"""The benchmark commands' figures (matplotlib, Agg backend), one function per figure.

=====================================  ===============================================================
`reward_vs_time(...)`                  every evaluation (`baselines.write_results`): median and mean J
                                       vs time per controller with the `BANDS` quantiles; right:
                                       peaks covered
`reward_advantage(...)`                Exp. 1 (paper Fig. 4): mean J of Lloyd and the GNN vs time, the
                                       mean and median reward advantage (GNN - Lloyd, per trial) with
                                       its 10-90 % and 25-75 % quantile bands; right: peaks covered
`final_histogram(...)`                 Exp. 1 (paper Fig. 5): histogram of the final J per controller
`communication(...)`                   Exp. 2 (paper Fig. 6): mean J vs time for K = 0, 1, 2, the
                                       ablated K = 2 and Lloyd; right: peaks covered
`advantage_heatmap(...)`               Exp. 3 / 4 (paper Fig. 8): mean final reward advantage over
                                       Lloyd, train condition x test condition
`trajectories(...)`, `trajectory_panel`  paper Fig. 7: Lloyd (dashed) vs GNN (solid) paths over φ
=====================================  ===============================================================

Units: positions are in the environment's length units, J = -Σ_i ∫ ||p_i - q||² φ(q) dq (with
∫ φ = 1) in squared units, time in steps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from benchmarks.evaluate import Evaluation  # noqa: E402

REWARD_LABEL = "coverage reward J (units², higher is better)"
TIME_LABEL = "time step t (steps)"
PEAKS_LABEL = "peaks covered (% of the density's peaks)"
#: The quantile bands (low, high) drawn around a curve over episodes: 10-90 % and 25-75 %.
BANDS = ((0.1, 0.9), (0.25, 0.75))

#: One colour per controller, the same in every figure.
COLOURS = {
    "Lloyd": "tab:red",
    "GNN (K=2)": "tab:blue",
    "Expert": "tab:green",
    "GNN (K=1)": "tab:purple",
    "GNN (K=0)": "tab:brown",
    "GNN (K=2, no communication)": "tab:gray",
}


def _colour(name: str, index: int) -> str:
    return COLOURS.get(name, f"C{index % 10}")


def _save(fig: plt.Figure, path: Path) -> None:
    fig.savefig(path, dpi=130)
    plt.close(fig)


def reward_vs_time(results: Mapping[str, Evaluation], path: Path, title: str) -> None:
    """Median J vs time per controller with 25-75 % and 10-90 % quantile bands, plus peaks covered."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for name, result in results.items():
        t = np.arange(result.rewards.shape[1])
        line = left.plot(t, np.median(result.rewards, axis=0), label=f"{name} (median)")[0]
        left.plot(t, result.rewards.mean(axis=0), color=line.get_color(), linestyle=":", label=f"{name} (mean)")
        for low, high in BANDS:
            left.fill_between(
                t, np.quantile(result.rewards, low, axis=0), np.quantile(result.rewards, high, axis=0),
                color=line.get_color(), alpha=0.15, linewidth=0,
            )
        right.plot(t, 100 * np.nanmean(result.peaks, axis=0), color=line.get_color(), label=name)
    left.set(xlabel="time step t", ylabel="coverage reward J (higher is better)", title=title)
    left.set_yscale("symlog", linthresh=1.0)
    left.grid(alpha=0.3)
    left.legend(fontsize=8)
    right.set(xlabel="time step t", ylabel="peaks covered (%)", ylim=(0, 100), title="peaks within sensing range")
    right.grid(alpha=0.3)
    right.legend(fontsize=8)
    fig.text(0.01, 0.01, "bands: 25-75 % and 10-90 % quantiles over episodes", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def reward_advantage(lloyd: Evaluation, gnn: Evaluation, expert: Evaluation | None, path: Path, title: str,
                     gnn_name: str = "GNN (K=2)") -> None:
    """Exp. 1, paper Fig. 4: J and the per-trial reward advantage vs time; peaks covered vs time."""
    if not np.array_equal(lloyd.seeds, gnn.seeds):
        raise ValueError("the reward advantage needs both controllers on the same seeds")
    advantage = gnn.rewards - lloyd.rewards
    t = np.arange(lloyd.rewards.shape[1])
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.8), width_ratios=[1.35, 1], layout="constrained")
    for (low, high), alpha in zip(BANDS, (0.15, 0.3)):
        left.fill_between(t, np.quantile(advantage, low, axis=0), np.quantile(advantage, high, axis=0),
                          color="black", alpha=alpha, linewidth=0,
                          label=f"advantage, {int(100 * low)}-{int(100 * high)} % quantiles")
    left.plot(t, advantage.mean(axis=0), color="black", linewidth=2, label="advantage GNN − Lloyd (mean)")
    left.plot(t, np.median(advantage, axis=0), color="black", linestyle="--", linewidth=1.5,
              label="advantage GNN − Lloyd (median)")
    left.plot(t, lloyd.rewards.mean(axis=0), color=COLOURS["Lloyd"], linewidth=2, label="Lloyd (mean J)")
    left.plot(t, gnn.rewards.mean(axis=0), color=_colour(gnn_name, 0), linewidth=2, label=f"{gnn_name} (mean J)")
    left.axhline(0.0, color="0.5", linewidth=0.8)
    left.set(xlabel=TIME_LABEL, ylabel=f"{REWARD_LABEL}\nor reward advantage (units²)", xlim=(0, t[-1]),
             title="coverage reward and reward advantage")
    left.grid(alpha=0.3)
    left.legend(fontsize=8, loc="best", framealpha=0.9)
    for name, result, style in (("Lloyd", lloyd, "-"), (gnn_name, gnn, "-"), ("Expert", expert, ":")):
        if result is not None:
            right.plot(t, 100 * np.nanmean(result.peaks, axis=0), color=_colour(name, 0), linestyle=style,
                       linewidth=2, label=f"{name}: {100 * np.nanmean(result.final_peaks):.0f} % at t={t[-1]}")
    right.set(xlabel=TIME_LABEL, ylabel=PEAKS_LABEL, ylim=(0, 100), xlim=(0, t[-1]),
              title="mean fraction of peaks within sensing range")
    right.grid(alpha=0.3)
    right.legend(fontsize=8, loc="best", framealpha=0.9)
    fig.suptitle(title)
    _save(fig, path)


def final_histogram(results: Mapping[str, Evaluation], path: Path, title: str) -> None:
    """Exp. 1, paper Fig. 5: histogram of the final coverage reward of each controller."""
    finals = {name: result.final_rewards for name, result in results.items()}
    values = np.concatenate(list(finals.values()))
    low, high = float(values.min()), float(values.max())
    if not high > low:
        low, high = low - 1.0, high + 1.0
    bins = np.linspace(low, high, 31)
    fig, ax = plt.subplots(figsize=(8.5, 4.8), layout="constrained")
    for index, (name, final) in enumerate(finals.items()):
        colour = _colour(name, index)
        ax.hist(final, bins=bins, color=colour, alpha=0.35)
        ax.hist(final, bins=bins, color=colour, histtype="step", linewidth=1.8,
                label=f"{name}: mean {final.mean():.1f}, median {np.median(final):.1f}")
        ax.axvline(final.mean(), color=colour, linestyle="--", linewidth=1.2)
    handles, _ = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="0.3", linestyle="--", label="dashed lines: means"))
    ax.set(xlabel=f"final {REWARD_LABEL}", ylabel="trials (count)", title=title)
    ax.grid(alpha=0.3)
    ax.legend(handles=handles, fontsize=8, loc="best", framealpha=0.9)
    _save(fig, path)


def communication(results: Mapping[str, Evaluation], path: Path, title: str) -> None:
    """Exp. 2, paper Fig. 6: mean J vs time per model (25-75 % band, zoom on the last quarter), and
    peaks covered."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 5.2), width_ratios=[1.35, 1], layout="constrained")
    steps = next(iter(results.values())).rewards.shape[1] - 1
    t = np.arange(steps + 1)
    start = int(0.75 * steps)
    zoom = left.inset_axes([0.52, 0.07, 0.45, 0.42])
    for index, (name, result) in enumerate(results.items()):
        colour = _colour(name, index)
        style = "--" if "no communication" in name else "-"
        mean = result.rewards.mean(axis=0)
        left.plot(t, mean, color=colour, linestyle=style, linewidth=2,
                  label=f"{name}: final mean J {result.final_rewards.mean():.1f}")
        left.fill_between(t, np.quantile(result.rewards, 0.25, axis=0), np.quantile(result.rewards, 0.75, axis=0),
                          color=colour, alpha=0.08, linewidth=0)
        zoom.plot(t[start:], mean[start:], color=colour, linestyle=style, linewidth=1.8)
        right.plot(t, 100 * np.nanmean(result.peaks, axis=0), color=colour, linestyle=style, linewidth=2)
    zoom.set_title(f"mean J, t = {start}..{steps}", fontsize=8)
    zoom.tick_params(labelsize=7)
    zoom.grid(alpha=0.3)
    left.indicate_inset_zoom(zoom, edgecolor="0.4")
    left.set(xlabel=TIME_LABEL, ylabel=REWARD_LABEL, xlim=(0, steps), title="mean coverage reward (bands: 25-75 %)")
    left.grid(alpha=0.3)
    right.set(xlabel=TIME_LABEL, ylabel=PEAKS_LABEL, ylim=(0, 100), xlim=(0, steps),
              title="mean fraction of peaks within sensing range")
    right.grid(alpha=0.3)
    fig.legend(*left.get_legend_handles_labels(), loc="outside lower center", ncol=3, fontsize=8)
    fig.suptitle(title)
    _save(fig, path)


def advantage_heatmap(advantage: np.ndarray, labels: Sequence[str], quantity: str, path: Path, title: str,
                      stderr: np.ndarray | None = None) -> None:
    """Exp. 3 / 4, paper Fig. 8: mean final reward advantage over Lloyd; rows train, columns test.

    `advantage` (n, n): [train i, test j]; `quantity` names the varied condition with its unit,
    e.g. "sensing radius r (units)".
    """
    advantage = np.asarray(advantage, dtype=float)
    span = float(np.nanmax(np.abs(advantage))) if np.isfinite(advantage).any() else 1.0
    span = span if span > 0 else 1.0
    fig, ax = plt.subplots(figsize=(6.6, 5.8), layout="constrained")
    image = ax.imshow(advantage, cmap="RdBu", norm=TwoSlopeNorm(vcenter=0.0, vmin=-span, vmax=span), origin="upper")
    n = len(labels)
    for i in range(n):
        for j in range(n):
            value = advantage[i, j]
            text = f"{value:+.1f}" + (f"\n±{stderr[i, j]:.1f}" if stderr is not None else "")
            ax.text(j, i, text, ha="center", va="center", fontsize=9,
                    color="white" if abs(value) > 0.6 * span else "black",
                    fontweight="bold" if i == j else "normal")
        ax.add_patch(plt.Rectangle((i - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="black", linewidth=1.5))
    ax.set_xticks(range(n), labels)
    ax.set_yticks(range(n), labels)
    ax.set(xlabel=f"test {quantity}", ylabel=f"train {quantity}", title=title)
    bar = fig.colorbar(image, ax=ax, shrink=0.85)
    bar.set_label("mean final reward advantage GNN − Lloyd (units²)")
    ax.text(0.0, -0.16, "blue: GNN better than Lloyd; boxed: train = test; ± standard error over trials",
            transform=ax.transAxes, fontsize=7, va="top")
    _save(fig, path)


def _legend_handles() -> list[Line2D]:
    return [
        Line2D([], [], color="black", linestyle=(0, (3, 2)), label="Lloyd path (dashed)"),
        Line2D([], [], color="black", linestyle="-", label="GNN path (solid)"),
        Line2D([], [], linestyle="none", marker="o", color="white", markeredgecolor="black", markersize=4,
               label="start (shared)"),
        Line2D([], [], linestyle="none", marker="X", color="0.7", markeredgecolor="black", label="Lloyd end"),
        Line2D([], [], linestyle="none", marker="o", color="0.7", markeredgecolor="black", label="GNN end"),
        Line2D([], [], linestyle="none", marker="+", color="black", markersize=9, markeredgewidth=2,
               label="density peak centre"),
    ]


def _is_long(scene: Mapping) -> bool:
    x0, y0, x1, y1 = scene["bounds"]
    return (y1 - y0) > (x1 - x0)


def draw_trajectories(scene: Mapping, ax: plt.Axes) -> None:
    """Paper Fig. 7 in `ax`: Lloyd (dashed) and GNN (solid) paths over the density heatmap.

    `scene`: "density" (nx, ny) φ, "mask" (nx, ny) bool, "bounds" (x0, y0, x1, y1), "outline" (V, 2),
    "means" (K, 2) peak centres, "lloyd" and "gnn" (T + 1, N, 2) positions, "lloyd_final" and
    "gnn_final" final J, "title". A domain longer in y than in x is drawn with y to the right (as
    the renderer does). Robot i has the same colour in both paths.
    """
    x0, y0, x1, y1 = scene["bounds"]
    swap = _is_long(scene)
    density = np.ma.masked_where(~np.asarray(scene["mask"]), np.asarray(scene["density"]))
    cmap = plt.get_cmap("Blues").with_extremes(bad="0.6")

    def xy(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points = np.asarray(points)
        return (points[..., 1], points[..., 0]) if swap else (points[..., 0], points[..., 1])

    if swap:
        image = ax.imshow(density, origin="lower", extent=(y0, y1, x0, x1), cmap=cmap, interpolation="nearest")
    else:
        image = ax.imshow(density.T, origin="lower", extent=(x0, x1, y0, y1), cmap=cmap, interpolation="nearest")
    outline = np.vstack([scene["outline"], scene["outline"][:1]])
    ax.plot(*xy(outline), color="black", linewidth=1.5)
    lloyd, gnn = np.asarray(scene["lloyd"]), np.asarray(scene["gnn"])
    palette = plt.get_cmap("tab20" if lloyd.shape[1] > 10 else "tab10")
    for i in range(lloyd.shape[1]):
        colour = palette(i % palette.N)
        ax.plot(*xy(lloyd[:, i]), color=colour, linestyle=(0, (3, 2)), linewidth=1.3)
        ax.plot(*xy(gnn[:, i]), color=colour, linestyle="-", linewidth=1.7)
        ax.plot(*xy(lloyd[-1, i]), marker="X", color=colour, markeredgecolor="black", markersize=7)
        ax.plot(*xy(gnn[-1, i]), marker="o", color=colour, markeredgecolor="black", markersize=7)
    ax.plot(*xy(gnn[0]), linestyle="none", marker="o", color="white", markeredgecolor="black", markersize=4)
    if len(scene["means"]):
        ax.plot(*xy(scene["means"]), linestyle="none", marker="+", color="black", markersize=11, markeredgewidth=2)
    ax.set_aspect("equal")
    ax.set_xlim(*((y0, y1) if swap else (x0, x1)))
    ax.set_ylim(*((x0, x1) if swap else (y0, y1)))
    ax.set(xlabel="y (units)" if swap else "x (units)", ylabel="x (units)" if swap else "y (units)")
    ax.set_title(f"{scene['title']}\nfinal J: Lloyd {scene['lloyd_final']:.1f}, GNN {scene['gnn_final']:.1f} (units²)",
                 fontsize=10)
    bar = ax.figure.colorbar(image, ax=ax, fraction=0.025 if swap else 0.046, pad=0.01 if swap else 0.03)
    bar.set_label("density φ (1/units²)", fontsize=8)
    bar.ax.tick_params(labelsize=7)


def trajectories(scene: Mapping, path: Path, title: str | None = None) -> None:
    """One qualitative scene (see `draw_trajectories`) as its own figure."""
    long = _is_long(scene)
    fig, ax = plt.subplots(figsize=(14, 4.2) if long else (8, 7.6), layout="constrained")
    draw_trajectories(scene, ax)
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncol=6 if long else 3, fontsize=8)
    if title:
        fig.suptitle(title)
    _save(fig, path)


def trajectory_panel(scenes: Sequence[Mapping], path: Path, title: str) -> None:
    """All qualitative scenes in one figure (long domains one per row, square ones side by side)."""
    long = [s for s in scenes if _is_long(s)]
    square = [s for s in scenes if not _is_long(s)]
    columns = max(1, len(square))
    heights = [3.4] * len(long) + ([6.4] if square else [])
    fig = plt.figure(figsize=(15, sum(heights) + 0.9), layout="constrained")
    grid = fig.add_gridspec(len(heights), columns, height_ratios=heights)
    for row, scene in enumerate(long):
        draw_trajectories(scene, fig.add_subplot(grid[row, :]))
    for column, scene in enumerate(square):
        draw_trajectories(scene, fig.add_subplot(grid[len(long), column]))
    fig.legend(handles=_legend_handles(), loc="outside lower center", ncol=6, fontsize=9)
    fig.suptitle(title)
    _save(fig, path)
