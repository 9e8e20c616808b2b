"""The imitation pipeline on CoverageControl's task in miniature: map datasets sampled every k-th
state and labelled by ClairvoyantCVT, a GNN with map perception trained on them, DAgger."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coverage_env.config import CoverageConfig
from imitation.__main__ import main
from imitation.dataset import DatasetError, load, make_expert, rollout
from policies import ClairvoyantCVT, ExpertPolicy
from policies.gnn import GNNPolicy, load_checkpoint
from policies.rollout import rollout as batched_rollout

#: A CoverageControl-like world small enough for tests (as tests/test_coveragecontrol.small_cc).
SMALL = dict(width=128.0, length=128.0, n_robots=6, n_peaks=6, sigma_range=(6.0, 9.0), sensor_size=16.0,
             comm_radius=40.0, local_map_size=48.0, max_speed=3.0, max_cycles=12, obs_map_size=8)
SMALL_OPTIONS = ["--task", "coveragecontrol", "--obs-mode", "maps", "--width", "128", "--length", "128",
                 "--n-robots", "6", "--n-peaks", "6", "--sigma-range", "6", "9", "--sensor-size", "16",
                 "--comm-radius", "40", "--local-map-size", "48", "--max-speed", "3", "--max-cycles", "12",
                 "--obs-map-size", "8"]
MODEL_OPTIONS = ["--perception", "cnn", "--map-size", "8", "--cnn-layers", "2", "--cnn-channels", "4",
                 "--cnn-features", "8", "--k-hops", "2", "--shift-scale", "0.025", "--offset-scale", "0.1",
                 "--mass-scale", "6"]


def small_config() -> CoverageConfig:
    return CoverageConfig.coveragecontrol(obs_mode="maps", **SMALL)


def test_sampled_rollout_keeps_every_kth_state_of_the_full_one():
    config = small_config()
    full = batched_rollout(ClairvoyantCVT(), config, [3, 4], record=("features", "positions", "maps", "actions"))
    sampled = rollout(config, [3, 4], ClairvoyantCVT(), sample_every=5)
    kept = [0, 5, 10]
    assert sampled["maps"].dtype == np.float16 and sampled["maps"].shape == (2, 3, 6, 5, 8, 8)
    np.testing.assert_array_equal(sampled["maps"], full["maps"][:, kept])
    np.testing.assert_array_equal(sampled["features"], full["features"][:, kept])
    np.testing.assert_array_equal(sampled["positions"], full["positions"][:, kept].astype(np.float32))
    np.testing.assert_array_equal(sampled["actions"], full["actions"][:, kept])


def test_experts_are_made_by_name_and_unknown_ones_refused():
    assert isinstance(make_expert({"policy": "ClairvoyantCVT"}), ClairvoyantCVT)
    assert isinstance(make_expert({"n_runs": 3}), ExpertPolicy)
    with pytest.raises(ValueError, match="unknown expert policy 'Oracle'"):
        make_expert({"policy": "Oracle"})
    with pytest.raises(ValueError, match="takes no settings"):
        make_expert({"policy": "ClairvoyantCVT", "n_runs": 3})


def test_map_pipeline_in_miniature(tmp_path, capsys):
    data, model = tmp_path / "data", tmp_path / "models" / "cc.pt"
    main(["generate", "--out", str(data), "--episodes", "4", "--shard-size", "2", "--workers", "1",
          "--expert", "ClairvoyantCVT", "--sample-every", "4", *SMALL_OPTIONS])
    manifest = json.loads((data / "manifest.json").read_text())
    assert manifest["expert"] == {"policy": "ClairvoyantCVT"} and manifest["sample_every"] == 4
    assert "maps" in manifest["arrays"]
    loaded = load(data)
    assert loaded["maps"].shape == (4, 3, 6, 5, 8, 8) and loaded["maps"].dtype == np.float16
    expected = rollout(small_config(), [0, 1], ClairvoyantCVT(), sample_every=4)
    for name, array in expected.items():
        np.testing.assert_array_equal(loaded[name][:2], array)

    main(["train", "--data", str(data), "--out", str(model), "--epochs", "3", "--batch-size", "4", "--lr", "3e-3",
          *MODEL_OPTIONS])
    network, metadata = load_checkpoint(model)
    assert network.config.takes_maps and CoverageConfig.from_json(metadata["env_config"]) == small_config()
    history = metadata["training"]
    assert history["epochs"] == 3 and np.isfinite(history["best_val_loss"])

    main(["dagger", "--data", str(data), "--init", str(model), "--out", str(tmp_path / "models" / "cc-dagger.pt"),
          "--rounds", "1", "--episodes-per-round", "2", "--epochs", "1", "--batch-size", "4"])
    rounds = load(tmp_path / "models" / "cc-dagger.rollouts" / "round-00")
    assert rounds["maps"].shape == (2, 3, 6, 5, 8, 8)
    relabelled = json.loads((tmp_path / "models" / "cc-dagger.rollouts" / "round-00" / "manifest.json").read_text())
    assert relabelled["sample_every"] == 4 and relabelled["expert"] == {"policy": "ClairvoyantCVT"}
    assert relabelled["note"] == {"dagger_round": 0, "expert_share": 0.0}
    # A DAgger round's folder is a dataset like any other: DAgger can start from it.
    main(["dagger", "--data", str(tmp_path / "models" / "cc-dagger.rollouts" / "round-00"), "--init", str(model),
          "--out", str(tmp_path / "again" / "cc.pt"), "--rounds", "1", "--episodes-per-round", "1", "--first-seed",
          "7000", "--epochs", "1", "--batch-size", "4"])
    # The learner drove: its states differ from the expert's own rollouts of those seeds.
    expert_states = rollout(small_config(), rounds["seeds"], ClairvoyantCVT(), sample_every=4)
    assert not np.array_equal(rounds["positions"][:, 1:], expert_states["positions"][:, 1:])
    # ... and the labels are the clairvoyant's in the states the learner visited.
    assert np.abs(rounds["actions"]).max() <= 3.0 + 1e-6

    policy = GNNPolicy.from_checkpoint(tmp_path / "models" / "cc-dagger.pt")
    episode = batched_rollout(policy, small_config(), [50], record=("reward",))
    assert np.isfinite(episode["reward"]).all()
    capsys.readouterr()


def test_a_map_shard_with_wrong_map_dtype_is_refused(tmp_path):
    data = tmp_path / "data"
    main(["generate", "--out", str(data), "--episodes", "1", "--workers", "1", "--expert", "ClairvoyantCVT",
          "--sample-every", "6", *SMALL_OPTIONS])
    shard = data / "shard-00000.npz"
    with np.load(shard) as arrays:
        content = {name: arrays[name] for name in arrays.files}
    content["maps"] = content["maps"].astype(np.float32)
    np.savez_compressed(shard, **content)
    manifest = json.loads((data / "manifest.json").read_text())
    from coverage_env.files import sha256_file

    manifest["shards"]["0"]["sha256"] = sha256_file(shard)
    (data / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match=r"array maps is float32 .* expected float16 \(1, 2, 6, 5, 8, 8\)"):
        load(data)


def test_a_perception_model_refuses_data_without_maps(tmp_path, capsys):
    data = tmp_path / "data"
    options = [o for o in SMALL_OPTIONS if o not in ("--obs-mode", "maps")]
    main(["generate", "--out", str(data), "--episodes", "2", "--workers", "1", "--expert", "ClairvoyantCVT", *options])
    with pytest.raises(SystemExit):
        main(["train", "--data", str(data), "--out", str(tmp_path / "m.pt"), "--epochs", "1", *MODEL_OPTIONS])
    assert "this GNN takes maps" in capsys.readouterr().err


def test_datasets_that_keep_different_shares_of_their_states_are_refused_together(tmp_path):
    for folder, every, first in (("a", "4", "0"), ("b", "6", "10")):
        main(["generate", "--out", str(tmp_path / folder), "--episodes", "1", "--workers", "1", "--first-seed", first,
              "--expert", "ClairvoyantCVT", "--sample-every", every, *SMALL_OPTIONS])
    with pytest.raises(DatasetError, match=r"sample_every \[4, 6\]"):
        load([tmp_path / "a", tmp_path / "b"])


def _shard_checksums(folder) -> dict[str, str]:
    from coverage_env.files import sha256_file

    return {path.name: sha256_file(path) for path in sorted(folder.glob("shard-*.npz"))}


@pytest.mark.parametrize("backend", [["--workers", "2"], ["--ray"]], ids=["2 processes", "ray"])
def test_map_shards_are_byte_identical_whatever_runs_them(tmp_path, backend):
    """CoverageControl's task goes through `generate`'s process pool and Ray backend as the paper
    task does: the compressed map shards, their manifest checksums and contents equal one process's."""
    if backend == ["--ray"]:
        pytest.importorskip("ray")
    options = ["--episodes", "3", "--shard-size", "1", "--expert", "ClairvoyantCVT", "--sample-every", "4",
               *SMALL_OPTIONS]
    main(["generate", "--out", str(tmp_path / "one"), "--workers", "1", *options])
    main(["generate", "--out", str(tmp_path / "other"), *backend, *options])
    one, other = _shard_checksums(tmp_path / "one"), _shard_checksums(tmp_path / "other")
    assert len(one) == 3 and one == other
    manifests = [json.loads((tmp_path / name / "manifest.json").read_text()) for name in ("one", "other")]
    assert manifests[0]["shards"] == manifests[1]["shards"]
    for name, array in load(tmp_path / "one").items():
        np.testing.assert_array_equal(load(tmp_path / "other")[name], array)
