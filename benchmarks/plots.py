"""Figures shared by the benchmark commands (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.evaluate import Evaluation  # noqa: E402

QUANTILES = ((0.1, 0.9), (0.25, 0.75))


def reward_vs_time(results: Mapping[str, Evaluation], path: Path, title: str) -> None:
    """Median J vs time per controller with 25-75 % and 10-90 % quantile bands, plus peaks covered."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for name, result in results.items():
        t = np.arange(result.rewards.shape[1])
        line = left.plot(t, np.median(result.rewards, axis=0), label=f"{name} (median)")[0]
        left.plot(t, result.rewards.mean(axis=0), color=line.get_color(), linestyle=":", label=f"{name} (mean)")
        for low, high in QUANTILES:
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
