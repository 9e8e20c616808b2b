"""Expert datasets, behaviour cloning, DAgger and checkpoints, in miniature (issue: imitation)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from benchmarks.evaluate import evaluate_env
from imitation.dagger import dagger
from imitation.dataset import (
    ARRAYS,
    MANIFEST,
    DatasetError,
    generate,
    load,
    with_area_offsets,
)
from imitation.provenance import checkpoint_metadata
from imitation.train import TrainConfig, train_bc
from policies.gnn import GNNConfig, GNNPolicy, load_checkpoint, save_checkpoint
from tests.envs import EXPERT, SMALL


def _same(a: dict, b: dict) -> None:
    for name in ARRAYS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_pipeline_in_miniature(tmp_path):
    manifest = generate(tmp_path / "data", SMALL, 6, shard_size=3, expert=EXPERT, workers=1, progress=False)
    assert manifest["episodes"] == 6 and len(manifest["shards"]) == 2
    data = load(tmp_path / "data")
    assert data["features"].shape == (6, 8, 10, 3) and data["adjacency"].shape == (6, 8, 10, 10)
    np.testing.assert_array_equal(data["seeds"], np.arange(6))
    train = TrainConfig(epochs=2, batch_size=8, lr=1e-3)
    result = train_bc(data, GNNConfig(k_hops=1), train, progress=False)
    assert result.history[1]["train_loss"] < result.history[0]["train_loss"]
    path = save_checkpoint(tmp_path / "model.pt", result.model,
                           checkpoint_metadata(SMALL, {"episodes": 6}, result, train, "test",
                                               {"action_gain": 1.0, "edge_radius": None}))
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"state_dict", "metadata_json"}
    policy = GNNPolicy.from_checkpoint(path, expected_config=SMALL)
    evaluation = evaluate_env(policy, SMALL, [100])
    assert np.all(np.isfinite(evaluation.rewards))
    with pytest.raises(ValueError):
        load_checkpoint(path, expected_config=SMALL.replace(n_robots=5))


def test_dagger_relabels_learner_states_and_aggregates(tmp_path):
    generate(tmp_path / "data", SMALL, 3, shard_size=3, expert=EXPERT, workers=1, progress=False)
    base = load(tmp_path / "data")
    first = train_bc(base, GNNConfig(k_hops=1), TrainConfig(epochs=1, batch_size=8), progress=False)
    result, rounds = dagger(first.model, base, SMALL, rounds=2, episodes_per_round=2, first_seed=50,
                            out=tmp_path / "rollouts", train_config=TrainConfig(epochs=1, batch_size=8),
                            expert=EXPERT, log_csv=tmp_path / "logs" / "dagger.csv", progress=False)
    assert [r["episodes"] for r in rounds] == [5, 7]
    for tag in ("round-00", "round-01"):
        assert (tmp_path / "logs" / f"dagger-{tag}.csv").read_text().startswith("epoch,train_loss,val_loss")
    visited = load(tmp_path / "rollouts" / "round-00")
    np.testing.assert_array_equal(visited["seeds"], [50, 51])
    assert np.isfinite(result.best_val_loss)


def test_damaged_shard_is_refused_with_its_name(tmp_path):
    generate(tmp_path, SMALL, 2, shard_size=1, expert=EXPERT, workers=1, progress=False)
    shard = tmp_path / "shard-00001.npz"
    payload = bytearray(shard.read_bytes())
    payload[len(payload) // 2] ^= 0xFF
    shard.write_bytes(bytes(payload))
    with pytest.raises(DatasetError, match="shard-00001.npz"):
        load(tmp_path)
    manifest = generate(tmp_path, SMALL, 2, shard_size=1, expert=EXPERT, workers=1, progress=False)
    assert manifest["episodes"] == 2
    load(tmp_path)


def test_generation_with_other_settings_in_the_same_folder_is_refused(tmp_path):
    generate(tmp_path, SMALL, 1, shard_size=1, expert=EXPERT, workers=1, progress=False)
    with pytest.raises(DatasetError, match="config"):
        generate(tmp_path, SMALL.replace(n_robots=4), 1, shard_size=1, expert=EXPERT, workers=1, progress=False)


@pytest.mark.slow
def test_killed_generation_resumes_without_loss_or_duplicates(tmp_path):
    folder = tmp_path / "killed"
    episodes = 200  # written at 100-160 episodes/s here: the kill lands over a second before the end
    command = [sys.executable, "-m", "imitation", "generate", "--out", str(folder), "--episodes", str(episodes),
               "--shard-size", "1", "--workers", "1", "--expert-runs", "2", "--max-cycles", "8"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        manifest = folder / MANIFEST
        if manifest.exists() and len(json.loads(manifest.read_text())["shards"]) >= 2:
            break
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    partial = json.loads((folder / MANIFEST).read_text())
    assert 2 <= partial["episodes"] < episodes, "generation finished before it could be killed"
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    resumed = load(folder)
    np.testing.assert_array_equal(resumed["seeds"], np.arange(episodes))
    clean = tmp_path / "clean"
    generate(clean, SMALL, episodes, shard_size=1, expert={"n_runs": 2}, workers=1, progress=False)
    _same(resumed, load(clean))


@pytest.mark.slow
def test_ray_backend_gives_the_same_data_as_the_local_one(tmp_path):
    pytest.importorskip("ray")
    generate(tmp_path / "local", SMALL, 4, shard_size=2, expert=EXPERT, workers=2, progress=False)
    generate(tmp_path / "ray", SMALL, 4, shard_size=2, expert=EXPERT, use_ray=True, progress=False)
    _same(load(tmp_path / "local"), load(tmp_path / "ray"))


def test_growing_a_dataset_completes_its_short_last_shard(tmp_path):
    generate(tmp_path, SMALL, 3, shard_size=2, expert=EXPERT, workers=1, progress=False)
    manifest = generate(tmp_path, SMALL, 4, shard_size=2, expert=EXPERT, workers=1, progress=False)
    assert manifest["episodes"] == 4
    np.testing.assert_array_equal(load(tmp_path)["seeds"], np.arange(4))


def test_dagger_with_expert_mixing_keeps_the_round_with_the_best_validation_reward(tmp_path):
    from imitation.train import final_reward

    generate(tmp_path / "data", SMALL, 3, shard_size=3, expert=EXPERT, workers=1, progress=False)
    base = load(tmp_path / "data")
    first = train_bc(base, GNNConfig(k_hops=1), TrainConfig(epochs=1, batch_size=8), progress=False)
    validation = [70, 71]
    initial_reward = final_reward(GNNPolicy(first.model, action_gain=3), SMALL, validation)
    assert initial_reward != final_reward(GNNPolicy(first.model), SMALL, validation)
    result, rounds = dagger(first.model, base, SMALL, rounds=2, episodes_per_round=2, first_seed=50,
                            out=tmp_path / "rollouts", train_config=TrainConfig(epochs=1, batch_size=8, lr=1e-2),
                            expert=EXPERT, beta=0.5, validation_seeds=validation, action_gain=3, progress=False)
    assert rounds[0] == {"round": -1, "episodes": 3, "validation_final_reward": initial_reward}
    assert [r["expert_share"] for r in rounds[1:]] == [0.5, 0.25]
    best = max(r["validation_final_reward"] for r in rounds)
    assert final_reward(GNNPolicy(result.model, action_gain=3), SMALL, validation) == pytest.approx(best, rel=1e-9)


def test_the_action_gain_with_the_best_validation_reward_is_chosen_and_stored(tmp_path, capsys):
    from imitation.__main__ import main
    from imitation.gain import select_action_gain
    from imitation.train import final_rewards

    generate(tmp_path / "data", SMALL, 3, shard_size=3, expert=EXPERT, workers=1, progress=False)
    model = train_bc(load(tmp_path / "data"), GNNConfig(k_hops=1), TrainConfig(epochs=1, batch_size=8),
                     progress=False).model
    seeds, gains = [80, 81, 82], [0.5, 1.0, 4.0]
    best, table = select_action_gain(model, SMALL, seeds, gains)
    means = [final_rewards(GNNPolicy(model, action_gain=g), SMALL, seeds).mean() for g in gains]
    assert [row["gain"] for row in table] == gains
    np.testing.assert_allclose([row["mean"] for row in table], means, rtol=1e-12)
    assert best == gains[int(np.argmax(means))]
    with pytest.raises(ValueError, match="candidate"):
        select_action_gain(model, SMALL, seeds, [])

    path = save_checkpoint(tmp_path / "model.pt", model, {"env_config": SMALL, "note": "kept"})
    main(["gain", "--checkpoint", str(path), "--gains", *map(str, gains), "--episodes", "3", "--first-seed", "80",
          "--write"])
    assert f"best gain {best:g}" in capsys.readouterr().out
    policy = GNNPolicy.from_checkpoint(path)
    assert policy.action_gain == best and policy.metadata["note"] == "kept"
    assert policy.metadata["action_gain_selection"]["seeds"] == [80, 82]


def test_cosine_schedule_decays_the_learning_rate_to_zero_and_training_is_seeded(tmp_path):
    generate(tmp_path / "data", SMALL, 3, shard_size=3, expert=EXPERT, workers=1, progress=False)
    data = load(tmp_path / "data")
    config = TrainConfig(epochs=2, batch_size=8, lr=1e-3, schedule="cosine")
    runs = [train_bc(data, GNNConfig(k_hops=1), config, progress=False) for _ in range(2)]
    for a, b in zip(runs[0].model.state_dict().values(), runs[1].model.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    constant = train_bc(data, GNNConfig(k_hops=1), TrainConfig(epochs=2, batch_size=8, lr=1e-3), progress=False)
    assert constant.history[-1]["train_loss"] != runs[0].history[-1]["train_loss"]
    assert runs[0].history[0]["lr"] == pytest.approx(5e-4)  # half-way through the cosine
    assert runs[0].history[-1]["lr"] == pytest.approx(0.0, abs=1e-12)
    assert [row["lr"] for row in constant.history] == [1e-3, 1e-3]


@pytest.mark.parametrize("field, value", [("schedule", "linear"), ("epochs", 0), ("batch_size", 0), ("lr", 0.0),
                                          ("val_fraction", 1.0)])
def test_bad_training_settings_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        TrainConfig(**{field: value})


def test_pipeline_with_area_offsets_in_miniature(tmp_path):
    generate(tmp_path / "data", SMALL, 4, shard_size=2, expert=EXPERT, workers=1, progress=False)
    data = load(tmp_path / "data")
    architecture = GNNConfig(k_hops=2, area_offsets=True)
    with pytest.raises(ValueError, match="with_area_offsets"):
        train_bc(data, architecture, TrainConfig(epochs=1, batch_size=8), progress=False)
    data = with_area_offsets(data, SMALL)
    assert data["area_offsets"].shape == (4, 8, 10, 2)
    result = train_bc(data, architecture, TrainConfig(epochs=2, batch_size=8, lr=1e-3), progress=False)
    assert result.history[1]["train_loss"] < result.history[0]["train_loss"]
    path = save_checkpoint(tmp_path / "model.pt", result.model, {"env_config": SMALL})
    policy = GNNPolicy.from_checkpoint(path, expected_config=SMALL)
    assert policy.model.config.area_offsets
    assert np.all(np.isfinite(evaluate_env(policy, SMALL, [100]).rewards))
    # DAgger adds the offsets to the data it aggregates (the saved rollouts keep the plain arrays).
    _, rounds = dagger(result.model, load(tmp_path / "data"), SMALL, rounds=1, episodes_per_round=2, first_seed=60,
                       out=tmp_path / "rollouts", train_config=TrainConfig(epochs=1, batch_size=8), expert=EXPERT,
                       progress=False)
    assert rounds[0]["episodes"] == 6
    folder = tmp_path / "rollouts" / "round-00"
    (shard,) = json.loads((folder / MANIFEST).read_text())["shards"].values()
    with np.load(folder / shard["file"]) as saved:
        assert set(saved.files) == set(ARRAYS)
