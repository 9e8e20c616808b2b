"""Diverging training stops with an error, and checkpoints are checksummed and validated on load
(issue 11, items 2 and 3)."""

from __future__ import annotations

import hashlib
import json
import math
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from imitation.dagger import dagger
from imitation.dataset import generate, load
from imitation.train import TrainConfig, TrainingDiverged, train_bc, validation_loss
from policies import gnn
from policies.gnn import (
    CoverageGNN,
    GNNConfig,
    available_checkpoints,
    load_checkpoint,
    save_checkpoint,
)
from tests.envs import EXPERT, SMALL


@pytest.fixture(scope="module")
def expert_data(tmp_path_factory):
    """Three expert episodes of `SMALL` on disk (folder) and loaded (dict)."""
    folder = tmp_path_factory.mktemp("data")
    generate(folder, SMALL, 3, shard_size=3, expert=EXPERT, workers=1, progress=False)
    return folder, load(folder)


def _synthetic(episodes: int = 3, steps: int = 4, robots: int = 5) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    adjacency = np.broadcast_to(~np.eye(robots, dtype=bool), (episodes, steps, robots, robots)).copy()
    return {"features": rng.normal(size=(episodes, steps, robots, 3)), "adjacency": adjacency,
            "positions": rng.uniform(0, 10, size=(episodes, steps, robots, 2)),
            "actions": rng.normal(size=(episodes, steps, robots, 2)), "seeds": np.arange(episodes)}


def _documented_sha256(state: dict[str, torch.Tensor]) -> str:
    """The checksum as the policies.gnn docstring defines it, computed independently."""
    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].contiguous()
        digest.update(json.dumps([name, str(tensor.dtype), list(tensor.shape)]).encode())
        digest.update(tensor.numpy().tobytes())
    return digest.hexdigest()


def _rewrite(path, state=None, metadata_json=None) -> None:
    """Replace the state_dict and/or metadata_json inside the checkpoint `path`."""
    blob = torch.load(path, weights_only=True)
    torch.save({"state_dict": blob["state_dict"] if state is None else state,
                "metadata_json": blob["metadata_json"] if metadata_json is None else metadata_json}, path)


# ----------------------------------------------------------------------------------------- training
@pytest.mark.parametrize("field", ["features", "positions", "actions"])
def test_non_finite_training_data_is_refused_naming_the_field_and_count(field):
    data = _synthetic()
    data[field][1, 2, 0, 0] = np.nan
    data[field][2, 0, 3, 1] = np.inf
    with pytest.raises(ValueError, match=rf"training data: 2 of the {data[field].size} values of '{field}' are NaN or inf"):
        train_bc(data, GNNConfig(k_hops=1), TrainConfig(epochs=1, batch_size=4), progress=False)


def test_non_finite_area_offsets_are_refused():
    data = _synthetic()
    data["area_offsets"] = np.zeros((3, 4, 5, 2))
    data["area_offsets"][0, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="1 of the 120 values of 'area_offsets'"):
        train_bc(data, GNNConfig(k_hops=1, area_offsets=True), TrainConfig(epochs=1), progress=False)


@pytest.mark.parametrize("field, value", [("lr", math.inf), ("lr", math.nan), ("lr", -1e-3), ("lr", "0.1"),
                                          ("weight_decay", math.nan), ("weight_decay", math.inf),
                                          ("weight_decay", -0.1)])
def test_non_finite_or_negative_rates_are_refused(field, value):
    with pytest.raises(ValueError, match=rf"TrainConfig\.{field}=.*: must be a finite number"):
        TrainConfig(**{field: value})


def test_weights_that_overflow_stop_training_at_the_step():
    # Adam moves every weight by about lr on the first step: 1e39 overflows float32.
    with pytest.raises(TrainingDiverged, match=r"epoch 0, step 0: the step made weights NaN or inf: filters\.0"):
        train_bc(_synthetic(), GNNConfig(k_hops=1), TrainConfig(epochs=2, batch_size=4, lr=1e39), progress=False)


def test_a_non_finite_loss_stops_training_at_the_step():
    # Weights of about 1e30 stay finite, but the next forward pass overflows.
    with pytest.raises(TrainingDiverged, match=r"epoch 0, step 1: the training loss is (inf|nan)"):
        train_bc(_synthetic(), GNNConfig(k_hops=1), TrainConfig(epochs=2, batch_size=4, lr=1e30), progress=False)


def test_cli_train_that_diverges_fails_and_writes_no_checkpoint(expert_data, tmp_path, capsys):
    from imitation.__main__ import main

    out = tmp_path / "model.pt"
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--data", str(expert_data[0]), "--k-hops", "1", "--epochs", "1", "--batch-size", "8",
              "--lr", "1e39", "--out", str(out)])
    assert exit_info.value.code == 1
    assert "error: training diverged at epoch 0, step 0" in capsys.readouterr().err
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_dagger_round_that_diverges_raises_naming_the_round(expert_data, tmp_path):
    base = expert_data[1]
    with pytest.raises(TrainingDiverged, match="DAgger round 0: training diverged at epoch 0, step 0"):
        dagger(CoverageGNN(GNNConfig(k_hops=1)), base, SMALL, rounds=1, episodes_per_round=1, first_seed=50,
               out=tmp_path / "rollouts", train_config=TrainConfig(epochs=1, batch_size=8, lr=1e39), expert=EXPERT,
               progress=False)
    with pytest.raises(ValueError, match="dagger: rounds=0: must be an integer >= 1"):
        dagger(CoverageGNN(GNNConfig(k_hops=1)), base, SMALL, rounds=0, episodes_per_round=1, first_seed=50,
               out=tmp_path / "rollouts")


def test_dagger_that_keeps_the_initial_model_reports_its_finite_validation_loss(expert_data, tmp_path):
    base = expert_data[1]
    torch.manual_seed(0)
    initial = CoverageGNN(GNNConfig(k_hops=1))
    config = TrainConfig(epochs=1, batch_size=8, lr=1e-30)  # a round leaves the weights as they are
    result, rounds = dagger(initial, base, SMALL, rounds=1, episodes_per_round=1, first_seed=50,
                            out=tmp_path / "rollouts", train_config=config, expert=EXPERT,
                            validation_seeds=[70], progress=False)
    assert rounds[1]["validation_final_reward"] == rounds[0]["validation_final_reward"]
    assert result.best_epoch == -1
    assert math.isfinite(result.best_val_loss)
    assert result.best_val_loss == validation_loss(initial, base, config)


# -------------------------------------------------------------------------------------- checkpoints
def test_shipped_checkpoints_carry_the_documented_checksum():
    names = available_checkpoints()
    assert names
    for name in names:
        path = gnn.CHECKPOINT_DIR / f"{name}.pt"
        blob = torch.load(path, weights_only=True)
        metadata = json.loads(blob["metadata_json"])
        assert metadata["weights_sha256"] == _documented_sha256(blob["state_dict"]), name
        assert json.loads(path.with_suffix(".json").read_text()) == metadata, name
        load_checkpoint(path)


def test_flipped_bytes_in_a_shipped_checkpoint_are_detected(tmp_path):
    copy = tmp_path / "paper-k2.pt"
    shutil.copy(gnn.CHECKPOINT_DIR / "paper-k2.pt", copy)
    data = bytearray(copy.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(b ^ 0xFF for b in data[middle : middle + 64])
    copy.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=re.escape(str(copy)) + ".*do not match the checksum"):
        load_checkpoint(copy)


def test_a_damaged_archive_is_a_value_error_naming_the_file(tmp_path):
    copy = tmp_path / "paper-k2.pt"
    copy.write_bytes((gnn.CHECKPOINT_DIR / "paper-k2.pt").read_bytes()[:30000])
    with pytest.raises(ValueError, match=re.escape(str(copy)) + " is not a loadable GNN checkpoint"):
        load_checkpoint(copy)


def test_a_checkpoint_without_a_checksum_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", CoverageGNN(GNNConfig(k_hops=1)))
    metadata = json.loads(torch.load(path, weights_only=True)["metadata_json"])
    del metadata["weights_sha256"]
    _rewrite(path, metadata_json=json.dumps(metadata))
    with pytest.raises(ValueError, match=r"no weights checksum \('weights_sha256'\); re-save"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match="reserved"):
        save_checkpoint(tmp_path / "n.pt", CoverageGNN(), {"weights_sha256": "0" * 64})


def _with(metadata: dict, **changes) -> str:
    return json.dumps({**metadata, **changes})


@pytest.mark.parametrize("make, message", [
    (lambda m: "{not json", r"'metadata_json' is not valid JSON"),
    (lambda m: "[1, 2]", r"the metadata must be a JSON object, got list"),
    (lambda m: b"{}", r"'metadata_json' must be a string, got bytes"),
    (lambda m: json.dumps({k: v for k, v in m.items() if k != "architecture"}), r"invalid metadata: 'architecture' missing"),
    (lambda m: _with(m, architecture=[2, 64]), r"'architecture' is a list, expected a dict"),
    (lambda m: _with(m, torch_version=2), r"'torch_version' is a int, expected a str"),
    (lambda m: _with(m, weights_sha256=None), r"'weights_sha256' is a NoneType, expected a str"),
    (lambda m: _with(m, env_config="paper"), r"'env_config' is a str, expected a dict"),
    (lambda m: _with(m, architecture={**m["architecture"], "activation": ["relu"]}), r"invalid 'architecture'"),
    (lambda m: _with(m, architecture={**m["architecture"], "depth": 3}), r"invalid 'architecture'.*depth"),
    (lambda m: _with(m, format="coverage_env.gnn/0"), r"unsupported checkpoint format"),
], ids=["not-json", "not-an-object", "not-a-string", "no-architecture", "architecture-list", "torch-version-int",
        "checksum-null", "env-config-str", "activation-list", "unknown-field", "old-format"])
def test_bad_metadata_is_a_value_error_naming_the_file(tmp_path, make, message):
    path = save_checkpoint(tmp_path / "m.pt", CoverageGNN(GNNConfig(k_hops=1)), {"env_config": SMALL})
    _rewrite(path, metadata_json=make(json.loads(torch.load(path, weights_only=True)["metadata_json"])))
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*" + message):
        load_checkpoint(path)


def test_a_state_dict_that_is_not_tensors_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", CoverageGNN(GNNConfig(k_hops=1)))
    _rewrite(path, state={"filters.0.weight": [1.0]})
    with pytest.raises(ValueError, match="'state_dict' must map parameter names to tensors"):
        load_checkpoint(path)


def test_non_finite_weights_are_refused_on_save_and_on_load(tmp_path):
    model = CoverageGNN(GNNConfig(k_hops=1))
    with torch.no_grad():
        next(model.parameters()).view(-1)[0] = math.nan
    name = next(iter(dict(model.named_parameters())))
    with pytest.raises(ValueError, match=rf"refusing to save a model with non-finite weights: {re.escape(name)} \(1 values\)"):
        save_checkpoint(tmp_path / "nan.pt", model)
    assert not (tmp_path / "nan.pt").exists()

    path = save_checkpoint(tmp_path / "m.pt", CoverageGNN(GNNConfig(k_hops=1)))
    blob = torch.load(path, weights_only=True)
    state = {k: v.clone() for k, v in blob["state_dict"].items()}
    state[name].view(-1)[:3] = math.inf
    metadata = json.loads(blob["metadata_json"])
    metadata["weights_sha256"] = _documented_sha256(state)  # a consistent file: only the values are bad
    _rewrite(path, state=state, metadata_json=json.dumps(metadata))
    with pytest.raises(ValueError, match=rf"non-finite weights: {re.escape(name)} \(3 values\)"):
        load_checkpoint(path)


_CRAFTED = {  # architecture field: (value, the one-line refusal)
    "width": (100_000, r"filters\.0\.weight: shape \(2, 3, 64\) in the file, \(2, 3, 100000\) for the stored"),
    "mlp_hidden": (12_000, r"decoder\.0\.weight: shape \(32, 64\) in the file, \(12000, 64\) for the stored"),
    "k_hops": (10**12, r"filters\.0\.weight: shape \(2, 3, 64\) in the file, \(1000000000001, 3, 64\)"),
    "layers": (10**9, r"the stored architecture's layers=1000000000 needs more tensors than the 8 of its state_dict"),
}


def _crafted(tmp_path, field: str, value: int):
    """A checkpoint of GNNConfig(k_hops=1) whose metadata claims `field` = `value` (the checksum
    covers the weights only, so it still matches)."""
    path = save_checkpoint(tmp_path / f"{field}.pt", CoverageGNN(GNNConfig(k_hops=1)))
    metadata = json.loads(torch.load(path, weights_only=True)["metadata_json"])
    _rewrite(path, metadata_json=_with(metadata, architecture={**metadata["architecture"], field: value}))
    return path


@pytest.mark.parametrize("field", list(_CRAFTED))
def test_a_crafted_architecture_is_refused_by_its_shapes_before_any_model_is_built(tmp_path, field):
    value, message = _CRAFTED[field]
    path = _crafted(tmp_path, field, value)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*" + message):
        load_checkpoint(path)


def test_refusing_crafted_architectures_takes_no_memory_and_no_time(tmp_path):
    paths = [_crafted(tmp_path, field, value) for field, (value, _) in _CRAFTED.items()]
    script = ("import json, resource, sys, time\n"
              "from policies.gnn import load_checkpoint\n"
              "before, start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, time.perf_counter()\n"
              "for path in sys.argv[1:]:\n"
              "    try:\n        load_checkpoint(path)\n    except ValueError:\n        pass\n"
              "print(json.dumps([time.perf_counter() - start,\n"
              "                  (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024]))\n")
    done = subprocess.run([sys.executable, "-c", script, *map(str, paths)], capture_output=True, text=True, check=True,
                          timeout=120)
    seconds, megabytes = json.loads(done.stdout)
    assert seconds < 5.0 and megabytes < 50, (seconds, megabytes)  # the models claimed would take 10 GB to 10 TB
