"""The transfer cases of `python -m benchmarks coveragecontrol --transfer`, and their table.

Each case (`TRANSFER`) changes a few fields of the evaluated config (the ``--params`` variant, with
``--steps``): a larger world with the same robots and features, or with the same robots and
features per area; other team sizes; other communication radii; noisy position estimates
(`CoverageConfig.position_noise` σ in world units: the decentralized controllers observe with
them, the world and the references, ClairvoyantCVT and CentralizedCVT, run on the true positions,
so their rows equal their noise-free ones). `benchmarks.coveragecontrol`
runs every controller on each case's own saved test set and writes the case's result folder;
`transfer_table` gathers the headline numbers of those results, and `write_transfer` writes them
as ``transfer.json`` and ``transfer.md``: per case and controller, the mean cost over the horizon
÷ the clairvoyant's (per world, mean ± s.e.), and per learned controller the same mean ÷
DecentralizedCVT's, beside the 5.22 × reported for LPAC on a larger world.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from coverage_env.config import CoverageConfig
from coverage_env.files import atomic_write, write_json_atomic

#: Transfer cases: the config fields each changes (CoverageControl's world side is `width` and
#: `length`; robots start uniform over the whole world, its ``pRobotInitDist``).
TRANSFER: dict[str, dict[str, Any]] = {
    "world-2048-same-count": {"width": 2048.0, "length": 2048.0},
    "world-2048-same-density": {"width": 2048.0, "length": 2048.0, "n_robots": 128, "n_peaks": 128},
    "robots-16": {"n_robots": 16},
    "robots-64": {"n_robots": 64},
    "comm-64": {"comm_radius": 64.0},
    "comm-256": {"comm_radius": 256.0},
    "noise-1": {"position_noise": 1.0},
    "noise-5": {"position_noise": 5.0},
    "noise-10": {"position_noise": 10.0},
}

#: LPAC's mean cost over the horizon ÷ the clairvoyant's on a larger world than it was trained on
#: (an independent reproduction of LPAC, Agarwal et al., 2024).
LPAC_LARGER_WORLD = 5.22

#: Row label of the untransferred evaluation in the table.
BASE = "base"


def case_config(config: CoverageConfig, case: str) -> CoverageConfig:
    """`config` with the fields of transfer case `case` changed."""
    return config.replace(**TRANSFER[case])


def transfer_table(base: dict[str, Any] | None, cases: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The table of `cases` ({case: its result, as `benchmarks.coveragecontrol.evaluation.evaluate` returns
    it}), after a `BASE` row for `base` (the untransferred result, or None for no such row)."""
    results = ({BASE: base} if base is not None else {}) | cases
    return {"task": "coverage_env/CoverageControl-v0", "lpac_larger_world_horizon_ratio": LPAC_LARGER_WORLD,
            "rows": [_row(case, result) for case, result in results.items()]}


def _row(case: str, result: dict[str, Any]) -> dict[str, Any]:
    """The table's row of `result`. A result written by an earlier version of the command has no
    learned controllers and no ratios to DecentralizedCVT: those read as none."""
    config = result["config"]
    return {
        "case": case, "changes": TRANSFER.get(case, {}), "params": result["params"], "worlds": result["worlds"],
        "steps": result["steps"], "first_seed": result["seeds"][0], "world": [config["width"], config["length"]],
        "n_robots": config["n_robots"], "comm_radius": config["comm_radius"], "models": list(result.get("models", {})),
        "controllers": {name: {key: row.get(key) for key in ("horizon_ratio_mean", "horizon_ratio_se",
                                                          "over_decentralized_mean", "over_decentralized_se")}
                        for name, row in result["summary"].items()},
    }


def write_transfer(table: dict[str, Any], out: Path) -> None:
    """``transfer.md`` and ``transfer.json`` (the table) into `out`, each atomically."""
    with atomic_write(out / "transfer.md") as handle:
        handle.write(transfer_markdown(table).encode())
    write_json_atomic(out / "transfer.json", table)


def transfer_markdown(table: dict[str, Any]) -> str:
    """``transfer.md``: `table` as markdown."""
    rows = table["rows"]
    controllers = _union(name for row in rows for name in row["controllers"] if name != "ClairvoyantCVT")
    models = _union(name for row in rows for name in row["models"])
    intro = ("Each case changes the evaluated config as listed and has a saved, checksummed test set of its own "
             "(`transfer/<case>/test_set`) and its full result in `transfer/<case>/`; `base` is the unchanged "
             "evaluation (`results.json`).")
    lpac = (f"LPAC is reported to degrade to {LPAC_LARGER_WORLD} × the clairvoyant's mean cost over the horizon on a "
            "larger world than it was trained on (an independent reproduction of LPAC; LPAC is not run here).")
    ratios = ("Mean cost over the horizon ÷ the clairvoyant's (ClairvoyantCVT, 1 by definition), per world, mean ± "
              "s.e. over the worlds:")
    lines = ["# Transfer: controllers on changed coverage_env/CoverageControl-v0 worlds", "", intro, "", ratios, "",
             *_table(rows, controllers, "horizon_ratio")]
    if models:
        lines += ["", "Learned controllers' mean cost over the horizon ÷ DecentralizedCVT's, per world, mean ± s.e.:",
                  "", *_table(rows, models, "over_decentralized")]
    lines += ["", lpac]
    return "\n".join(lines) + "\n"


def _table(rows: list[dict[str, Any]], names: list[str], key: str) -> list[str]:
    """A markdown table: per row (case), the ``{key}_mean ± {key}_se`` of every controller of `names`."""
    lines = ["| case | changes | worlds | steps | " + " | ".join(names) + " |", "|---|---|---|---|" + "---|" * len(names)]
    for row in rows:
        changes = ", ".join(f"{field} {value:g}" for field, value in row["changes"].items()) or "—"
        cells = []
        for name in names:
            values = row["controllers"].get(name, {})
            mean = values.get(f"{key}_mean")
            cells.append("—" if mean is None else f"{mean:.3f} ± {values[f'{key}_se']:.3f}")
        lines.append(f"| {row['case']} | {changes} | {row['worlds']} | {row['steps']} | " + " | ".join(cells) + " |")
    return lines


def _union(names: Any) -> list[str]:
    """The distinct `names`, in order of first appearance."""
    return list(dict.fromkeys(names))
