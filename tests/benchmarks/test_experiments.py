"""The paper-experiment runner (`python -m benchmarks exp1..exp4|qualitative|all`), in --tiny mode.

Tiny mode: 2 trials of 6 steps, datasets of 4 expert episodes, 1 epoch; every model (K = 0, 1, 2
included) is trained into a temporary model cache, so nothing here depends on shipped checkpoints.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("pygame")

from benchmarks.__main__ import main
from benchmarks.models import ModelCache, ModelSpec, TrainingSizes
from imitation.train import TrainConfig
from coverage_env.config import CoverageConfig
from policies.gnn import CoverageGNN, GNNConfig, save_checkpoint

FILES = {
    "exp1": ["reward_advantage.png", "final_reward_histogram.png", "reward_vs_time.png", "experiment.json",
             "summary.json", "final.csv", "per_step.csv", "episodes.json", "advantage_per_step.csv"],
    "exp2": ["communication.png", "reward_vs_time.png", "experiment.json", "summary.json", "final.csv",
             "per_step.csv", "episodes.json"],
    "exp3": ["advantage_heatmap.png", "advantage.csv", "scale_up.csv", "experiment.json"],
    "exp4": ["advantage_heatmap.png", "advantage.csv", "scale_up.csv", "experiment.json"],
    "qualitative": ["trajectories.png", "trajectories_training.png", "trajectories_n20_m3.png",
                    "trajectories_square20.png", "trajectories_l_room.png", "episode_gnn.gif",
                    "episode_lloyd.gif", "experiment.json"],
}


def _tiny(command: str, out, models) -> list[str]:
    return [command, "--tiny", "--out", str(out), "--models", str(models), "--no-progress"]


@pytest.mark.slow
def test_all_in_tiny_mode_writes_every_figure_and_table_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    out, models = tmp_path / "run", tmp_path / "models"
    main(_tiny("all", out, models))

    for experiment, names in FILES.items():
        for name in names:
            path = out / experiment / name
            assert path.is_file() and path.stat().st_size > 0, path
    for name in ("results.md", "run.json"):
        assert (out / name).stat().st_size > 0
    report = (out / "results.md").read_text()
    for heading in ("Experiment 1", "Experiment 2", "Experiment 3", "Experiment 4", "Scale-up", "Qualitative"):
        assert heading in report
    assert "-65.2" in report and "-14.3" in report  # the paper's numbers sit next to ours

    exp1 = json.loads((out / "exp1" / "experiment.json").read_text())
    assert set(exp1["summary"]) == {"Lloyd", "GNN (K=2)", "Expert"}
    assert all(row["episodes"] == 2 for row in exp1["summary"].values())
    assert exp1["models"]["GNN (K=2)"]["source"] == "trained"  # tiny mode never uses shipped models
    exp3 = json.loads((out / "exp3" / "experiment.json").read_text())
    assert np.asarray(exp3["mean_advantage"]).shape == (4, 4) and np.isfinite(exp3["mean_advantage"]).all()
    exp4 = json.loads((out / "exp4" / "experiment.json").read_text())
    assert exp4["values"] == [5, 10, 20, 30]
    for data in (exp3, exp4):  # the scale-up case: every model on the base world scaled to Mode.scale_up robots
        assert data["scale_up"]["n_robots"] == 40 and len(data["scale_up"]["rows"]) == 4
        assert all(row["n_robots"] == 40 and np.isfinite(row["mean_advantage"]) for row in data["scale_up"]["rows"])
    assert [row["sensing_radius"] for row in exp3["scale_up"]["rows"]] == [1.0, 2.0, 3.0, 4.0]
    # one K=2 model serves exp1, exp2, the r=2 row of exp3 and the N=10 row of exp4
    assert exp3["models"]["r=2"]["identity"] == exp4["models"]["N=10"]["identity"] == \
        exp1["models"]["GNN (K=2)"]["identity"]
    # 9 models: K=0, K=1, K=2 (paper config), r=1, 3, 4, N=5, 20, 30
    assert len(list(models.glob("*.pt"))) == 9
    run = json.loads((out / "run.json").read_text())
    assert run["mode"] == "tiny" and set(run["seconds"]) >= {"exp1", "exp2", "exp3", "exp4", "qualitative"}

    # a rerun resumes: cached models and cached evaluations, nothing recomputed
    cells = sorted((out / "exp3" / "evaluations").glob("*.json"))
    assert len(cells) == 4 + 16 + 4 + 4  # Lloyd per test radius + every cell + the scale-up's Lloyd and models
    stamps = {path: path.stat().st_mtime_ns for path in cells}
    main(_tiny("exp3", out, models))
    assert {path: path.stat().st_mtime_ns for path in cells} == stamps
    exp3 = json.loads((out / "exp3" / "experiment.json").read_text())
    assert {model["source"] for model in exp3["models"].values()} == {"cache"}


def test_model_cache_uses_a_matching_shipped_checkpoint_only(tmp_path):
    config = CoverageConfig(max_cycles=6)
    shipped = tmp_path / "shipped"
    save_checkpoint(shipped / "paper-k2.pt", CoverageGNN(GNNConfig(k_hops=2)), {"env_config": config, "action_gain": 6.0})
    cache = ModelCache(tmp_path / "models", progress=False, shipped_dir=shipped)
    model = cache.resolve(ModelSpec(env=config, k_hops=2, shipped="paper-k2"))
    assert model.source == "shipped" and model.identity.startswith("shipped:paper-k2:")
    ablated = model.policy_copy(communication=False)
    assert ablated.action_gain == 6.0 and not ablated.communication  # the model's own gain by default
    assert model.policy_copy(action_gain=1.0).action_gain == 1.0

    sizes = TrainingSizes(episodes=2, shard_size=2, expert_runs=1, expert_iterations=5, workers=1,
                          train=TrainConfig(epochs=1, batch_size=8))
    other = config.replace(n_robots=4)  # the shipped model was trained for N = 10: train instead
    model = cache.resolve(ModelSpec(env=other, k_hops=2, sizes=sizes, shipped="paper-k2"))
    assert model.source == "trained" and "not usable" in model.note
    assert ModelCache(tmp_path / "models", progress=False).resolve(
        ModelSpec(env=other, k_hops=2, sizes=sizes)).source == "cache"
    assert ModelCache(tmp_path / "models", use_shipped=False, progress=False, shipped_dir=shipped).resolve(
        ModelSpec(env=config, k_hops=2, sizes=sizes, shipped="paper-k2")).source == "trained"
