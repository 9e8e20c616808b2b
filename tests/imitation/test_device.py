"""`--device` of `python -m imitation train/dagger/gain/rl`: the default, the refusal of a device
this machine lacks, bit-identical CPU results, the device in the checkpoint; the CUDA paths end to
end where a GPU is there (skipped otherwise)."""

from __future__ import annotations

import hashlib
import math

import pytest
import torch

from coverage_env.config import CoverageConfig
from imitation.__main__ import main
from imitation.dataset import generate
from imitation.device import default_device, device_description, resolve_device
from imitation.rl import RLConfig, train_ppo
from policies.gnn import CoverageGNN, GNNConfig, load_checkpoint
from tests.envs import EXPERT, SMALL

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
TINY_RL = RLConfig(num_envs=4, iterations=2, minibatch=16, epochs=2, validation_seeds=(2_000_000, 2), eval_every=2)


def _weights_sha256(model: torch.nn.Module) -> str:
    digest = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    folder = tmp_path_factory.mktemp("device") / "data"
    generate(folder, SMALL, 4, shard_size=2, expert=EXPERT, workers=1, progress=False)
    return folder


def _train(data, out, *options) -> tuple[str, dict]:
    main(["train", "--data", str(data), "--out", str(out), "--epochs", "2", "--batch-size", "8", "--k-hops", "2",
          *options])
    model, metadata = load_checkpoint(out)
    return _weights_sha256(model), metadata


def test_the_default_device_is_cuda_exactly_when_torch_has_it():
    assert default_device() == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device(None) == torch.device(default_device())
    assert resolve_device("cpu") == torch.device("cpu") and device_description("cpu") == "cpu"


@pytest.mark.parametrize("name, why", [("gpu", "is not a torch device"), ("cuda:99", "is not available"),
                                       ("cuda:-1", "is not a torch device")])
def test_a_device_this_machine_lacks_is_refused_naming_it(name, why):
    with pytest.raises(ValueError, match=f"device '{name}' {why}.*available: cpu"):
        resolve_device(name)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_a_gpu_is_refused():
    with pytest.raises(ValueError, match="device 'cuda' is not available on this machine; available: cpu"):
        resolve_device("cuda")


@pytest.mark.parametrize("command", ["train", "dagger", "gain", "rl"])
def test_every_command_refuses_an_unknown_device_before_any_work(command, tmp_path, capsys):
    argv = {"train": ["--data", str(tmp_path), "--out", str(tmp_path / "m.pt")],
            "dagger": ["--data", str(tmp_path), "--init", str(tmp_path / "i.pt"), "--out", str(tmp_path / "m.pt")],
            "gain": ["--checkpoint", str(tmp_path / "i.pt"), "--gains", "1"],
            "rl": ["--out", str(tmp_path / "m.pt")]}[command]
    (tmp_path / "i.pt").write_bytes(b"")
    with pytest.raises(SystemExit) as exit_info:
        main([command, *argv, "--device", "tpu9"])
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert exit_info.value.code == 2
    assert "argument --device: device 'tpu9' is not a torch device" in error
    assert sorted(path.name for path in tmp_path.iterdir()) == ["i.pt"]


def test_cpu_training_is_bit_identical_with_and_without_the_option_and_records_the_device(data, tmp_path):
    implicit, metadata = _train(data, tmp_path / "implicit.pt", *(["--device", "cpu"] if torch.cuda.is_available()
                                                                  else []))
    explicit, explicit_metadata = _train(data, tmp_path / "explicit.pt", "--device", "cpu")
    assert implicit == explicit
    assert metadata["training"]["device"] == explicit_metadata["training"]["device"] == "cpu"


def test_cpu_ppo_is_bit_identical_with_and_without_a_device():
    model = CoverageGNN(GNNConfig(k_hops=2))
    levels = {"Lloyd": 0.0}
    default = train_ppo(model, CoverageConfig(max_cycles=8), TINY_RL, levels=levels, progress=False)
    explicit = train_ppo(model, CoverageConfig(max_cycles=8), TINY_RL, levels=levels, progress=False, device="cpu")
    assert _weights_sha256(default.model) == _weights_sha256(explicit.model)
    assert default.summary()["device"] == explicit.summary()["device"] == "cpu"


@CUDA
def test_training_on_cuda_end_to_end_returns_a_cpu_model_close_to_the_cpu_one(data, tmp_path):
    _, metadata = _train(data, tmp_path / "cuda.pt", "--device", "cuda", "--augment", "flips")
    assert metadata["training"]["device"].startswith("cuda:0 (")
    cuda_model, _ = load_checkpoint(tmp_path / "cuda.pt")
    _train(data, tmp_path / "cpu.pt", "--device", "cpu", "--augment", "flips")
    cpu_model, _ = load_checkpoint(tmp_path / "cpu.pt")
    for (name, a), b in zip(cpu_model.state_dict().items(), cuda_model.state_dict().values()):
        assert b.device.type == "cpu"
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-4, msg=name)


@CUDA
def test_dagger_gain_and_ppo_on_cuda_end_to_end(data, tmp_path, capsys):
    _train(data, tmp_path / "bc.pt", "--device", "cuda")
    main(["dagger", "--data", str(data), "--init", str(tmp_path / "bc.pt"), "--out", str(tmp_path / "dagger.pt"),
          "--rounds", "1", "--episodes-per-round", "2", "--epochs", "1", "--batch-size", "8", "--device", "cuda"])
    assert load_checkpoint(tmp_path / "dagger.pt")[1]["training"]["device"].startswith("cuda:")
    main(["gain", "--checkpoint", str(tmp_path / "dagger.pt"), "--gains", "1", "2", "--episodes", "2", "--write",
          "--device", "cuda"])
    assert load_checkpoint(tmp_path / "dagger.pt")[1]["action_gain_selection"]["device"].startswith("cuda:")
    result = train_ppo(CoverageGNN(GNNConfig(k_hops=2)), CoverageConfig(max_cycles=8), TINY_RL,
                       levels={"Lloyd": 0.0}, progress=False, device="cuda")
    assert result.summary()["device"].startswith("cuda:")
    assert all(tensor.device.type == "cpu" for tensor in result.model.state_dict().values())


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
@pytest.mark.parametrize("figure", ["bc_training_cuda", "rl_training_cuda"])
def test_the_cuda_figures_are_skipped_without_a_gpu_not_faked(figure):
    from benchmarks.perf import FIGURES

    value, unit = FIGURES[figure](1)
    assert math.isnan(value) and unit.startswith("skipped: device 'cuda' is not available")


def test_the_cpu_rl_figure_times_ppo_iterations_on_the_cpu():
    from benchmarks.perf import FIGURES

    value, unit = FIGURES["rl_training_cpu"](1)
    assert math.isfinite(value) and value > 0 and "networks on cpu; collection" in unit
