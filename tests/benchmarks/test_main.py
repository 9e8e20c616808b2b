"""The README's main job runs on the shipped checkpoints and writes its outputs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from benchmarks.__main__ import COMMANDS, main
from benchmarks.main import compare_to_baselines
from coverage_env.config import CoverageConfig
from policies.gnn import GNNPolicy, available_checkpoints


def test_shipped_checkpoints_are_for_the_paper_config():
    names = ("paper-k0", "paper-k1", "paper-k2", "paper-k2-dagger", "paper-k2-area", "paper-k2-area-dagger")
    assert set(names) <= set(available_checkpoints())
    for name in names:
        policy = GNNPolicy.pretrained(name, expected_config=CoverageConfig())
        assert policy.metadata["data"]["episodes"] >= 4000
        assert policy.metadata["command"].startswith("python -m imitation")


def test_main_job_writes_table_comparison_and_pictures(tmp_path, capsys):
    main(["main", "--trials", "2", "--out", str(tmp_path)])
    printed = capsys.readouterr().out
    assert "GNN (K=2)" in printed and "beats Lloyd" in printed
    comparison = json.loads((tmp_path / "comparison.json").read_text())
    assert set(comparison) == {"GNN (K=2)", "GNN (K=2, DAgger)", "GNN (K=2, area offsets)",
                               "GNN (K=2, area offsets, DAgger)", "GNN (K=2, RL)", "GNN (K=2, area offsets, RL)"}
    for row in comparison.values():
        for figure in ("beats_lloyd", "gap_closed_mean", "gap_closed_median"):
            low, high = row[f"{figure}_ci95"]
            assert low <= row[figure] <= high
    for name in ("summary.json", "final.csv", "reward_vs_time.png", "episode.png"):
        assert (tmp_path / name).stat().st_size > 0
    table = (tmp_path / "results.md").read_text()
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name, row in summary.items():
        assert f"| {name} | {row['mean_final_reward']:.2f} |" in table
    assert f"--trials 2 --first-seed 10000 --out {tmp_path}" in table


def test_no_communication_adds_each_learned_controllers_ablation_on_the_same_episodes(tmp_path):
    from benchmarks.evaluate import evaluate
    from benchmarks.main import without_communication

    main(["main", "--trials", "3", "--out", str(tmp_path), "--controllers", "GNN (K=2, RL)", "--checkpoint",
          "mine=policies/checkpoints/paper-k2-area-dagger.pt", "--no-communication", "--versus", "GNN (K=2, RL)"])
    final: dict[str, list[float]] = {}
    with open(tmp_path / "final.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            final.setdefault(row["controller"], []).append(float(row["final_reward"]))
    assert list(final) == ["Lloyd", "GNN (K=2, RL)", "GNN (K=2, RL, no communication)", "mine",
                           "mine (no communication)", "Expert"]
    config, seeds = CoverageConfig(), range(10000, 10003)
    for name, policy in (("GNN (K=2, RL)", GNNPolicy.pretrained("paper-k2-rl", communication=False)),
                         ("mine", GNNPolicy.from_checkpoint("policies/checkpoints/paper-k2-area-dagger.pt",
                                                            communication=False))):
        alone = evaluate(policy, config, seeds).final_rewards
        assert final[without_communication(name)] == pytest.approx(alone.tolist(), abs=1e-6)
        assert not np.allclose(final[without_communication(name)], final[name])
    comparison = json.loads((tmp_path / "comparison.json").read_text())
    assert comparison["GNN (K=2, RL, no communication)"]["versus"] == "GNN (K=2, RL)"
    assert "--no-communication" in (tmp_path / "results.md").read_text()


def test_ablation_names_follow_exp2():
    from benchmarks.main import without_communication

    assert without_communication("GNN (K=2, RL)") == "GNN (K=2, RL, no communication)"
    assert without_communication("mine") == "mine (no communication)"


def _results(final, lloyd, expert) -> dict:
    return {name: SimpleNamespace(final_rewards=np.asarray(rewards, dtype=float))
            for name, rewards in (("Lloyd", lloyd), ("GNN", final), ("Expert", expert))}


def test_comparison_of_a_controller_halfway_between_lloyd_and_the_expert_in_every_episode():
    lloyd = -np.random.default_rng(0).gamma(2.0, 50.0, size=60)
    expert, halfway = lloyd + 40.0, lloyd + 20.0
    row = compare_to_baselines(_results(halfway, lloyd, expert))["GNN"]
    # Every resample keeps the per-episode offsets, so the intervals collapse onto the exact values.
    for figure, exact in (("beats_lloyd", 1.0), ("gap_closed_mean", 0.5), ("gap_closed_median", 0.5)):
        assert row[figure] == pytest.approx(exact)
        assert row[f"{figure}_ci95"] == pytest.approx([exact, exact])


def test_comparison_intervals_bracket_the_estimate_shrink_with_more_episodes_and_repeat():
    rng = np.random.default_rng(1)

    def episodes(n):
        lloyd = -rng.gamma(2.0, 80.0, size=n)
        expert = -rng.gamma(2.0, 0.5, size=n)
        final = lloyd + rng.uniform(-0.3, 1.0, size=n) * (expert - lloyd)
        return _results(final, lloyd, expert)

    few, many = episodes(25), episodes(400)
    rows = [compare_to_baselines(results)["GNN"] for results in (few, many)]
    for figure in ("beats_lloyd", "gap_closed_mean", "gap_closed_median"):
        for row in rows:
            low, high = row[f"{figure}_ci95"]
            assert low <= row[figure] <= high
        widths = [row[f"{figure}_ci95"][1] - row[f"{figure}_ci95"][0] for row in rows]
        assert widths[1] < widths[0]
    assert 0.0 < rows[1]["gap_closed_mean_ci95"][0] < 0.35 < rows[1]["gap_closed_mean_ci95"][1] < 1.0
    assert compare_to_baselines(few) == compare_to_baselines(few)


def test_versus_gives_the_paired_mean_difference_and_its_interval():
    rng = np.random.default_rng(2)
    lloyd = -rng.gamma(2.0, 50.0, size=300)
    expert = lloyd + 60.0
    shipped = lloyd + rng.uniform(0.0, 60.0, size=300)
    results = _results(shipped, lloyd, expert)
    results["candidate"] = SimpleNamespace(final_rewards=shipped + 2.0 + rng.normal(0.0, 1.0, size=300))
    comparison = compare_to_baselines(results, versus="GNN")
    assert "versus" not in comparison["GNN"] and "mean_difference" not in comparison["GNN"]
    row = comparison["candidate"]
    assert row["versus"] == "GNN"
    exact = np.mean(results["candidate"].final_rewards - shipped)
    assert row["mean_difference"] == pytest.approx(exact)
    low, high = row["mean_difference_ci95"]
    assert low < exact < high and 1.7 < low and high < 2.3  # paired: the ±30 J spread between episodes cancels


@pytest.mark.parametrize("argv, message", [
    (["--checkpoint", "no-equals-sign"], "expected NAME=PATH"),
    (["--checkpoint", "Lloyd=policies/checkpoints/paper-k2.pt"], "already a controller"),
    (["--checkpoint", "mine=does/not/exist.pt"], "no checkpoint file"),
    (["--controllers", "GNN (K=7)"], "invalid choice"),
])
def test_main_refuses_bad_controller_options(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["main", "--trials", "1", *argv])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_checkpoint_names_may_hold_equals_signs():
    from benchmarks.main import _named_checkpoint

    assert _named_checkpoint("GNN (K=2, mine)=policies/checkpoints/paper-k2.pt") == (
        "GNN (K=2, mine)", Path("policies/checkpoints/paper-k2.pt"))


def test_main_refuses_an_unknown_versus_and_repeated_names(tmp_path):
    with pytest.raises(SystemExit, match="not among the controllers"):
        main(["main", "--trials", "1", "--out", str(tmp_path), "--versus", "GNN (K=7)"])
    with pytest.raises(SystemExit, match="no-communication's rows"):
        main(["main", "--trials", "1", "--out", str(tmp_path), "--no-communication", "--checkpoint",
              "GNN (K=2, RL, no communication)=policies/checkpoints/paper-k2.pt"])
    with pytest.raises(SystemExit, match="must differ"):
        main(["main", "--trials", "1", "--out", str(tmp_path), "--checkpoint", "a=policies/checkpoints/paper-k2.pt",
              "--checkpoint", "a=policies/checkpoints/paper-k2-dagger.pt"])


def _modules_loaded_by(argv: list[str]) -> tuple[str, set[str]]:
    """The help `python -m benchmarks ARGV` prints, and the modules it loads (a fresh interpreter)."""
    script = ("import sys\nfrom benchmarks.__main__ import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n"
              "    pass\nprint('MODULES', *sorted(sys.modules))")
    printed = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True, check=True).stdout
    text, _, modules = printed.rpartition("MODULES ")
    return text, set(modules.split())


def test_help_lists_every_command_and_loads_none_of_them():
    text, modules = _modules_loaded_by(["--help"])
    for name in COMMANDS:
        assert f"    {name} " in text
    assert not {module for module, _ in COMMANDS.values()} & modules
    assert "torch" not in modules


def test_a_command_loads_only_its_own_module_and_has_its_arguments():
    text, modules = _modules_loaded_by(["calibrate", "--help"])
    assert "--spreads" in text and COMMANDS["calibrate"][1] in " ".join(text.split())
    assert {module for module, _ in COMMANDS.values()} & modules == {"benchmarks.calibrate"}
