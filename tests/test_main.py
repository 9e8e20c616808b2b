"""The README's main job runs on the shipped checkpoints and writes its outputs."""

from __future__ import annotations

import json

from benchmarks.__main__ import main
from coverage_env.config import CoverageConfig
from policies.gnn import GNNPolicy, available_checkpoints


def test_shipped_checkpoints_are_for_the_paper_config():
    assert {"paper-k0", "paper-k1", "paper-k2", "paper-k2-dagger"} <= set(available_checkpoints())
    for name in ("paper-k0", "paper-k1", "paper-k2", "paper-k2-dagger"):
        policy = GNNPolicy.pretrained(name, expected_config=CoverageConfig())
        assert policy.metadata["data"]["episodes"] >= 4000
        assert policy.metadata["command"].startswith("python -m imitation")


def test_main_job_writes_table_comparison_and_pictures(tmp_path, capsys):
    main(["main", "--trials", "2", "--out", str(tmp_path)])
    printed = capsys.readouterr().out
    assert "GNN (K=2)" in printed and "beats Lloyd" in printed
    comparison = json.loads((tmp_path / "comparison.json").read_text())
    assert set(comparison) == {"GNN (K=2)", "GNN (K=2, DAgger)"}
    for name in ("summary.json", "final.csv", "reward_vs_time.png", "episode.png"):
        assert (tmp_path / name).stat().st_size > 0
