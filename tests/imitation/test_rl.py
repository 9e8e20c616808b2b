"""PPO (`imitation.rl`): a short run improves a deliberately weakened policy, metadata and
weights-only loading, per-robot credit, resume after SIGKILL, refusal of a diverged run."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torchrl")
import torch  # noqa: E402

from coverage_env.config import CoverageConfig  # noqa: E402
from imitation.rl import RLConfig, fold_gain, limit_speed, rl_metadata, train_ppo  # noqa: E402
from imitation.train import TrainingDiverged, final_rewards  # noqa: E402
from policies.gnn import GNNPolicy, load_checkpoint, save_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SHORT = CoverageConfig(max_cycles=16)


def test_fold_gain_equals_policy_gain():
    from coverage_env.sim import CoverageSim

    policy = GNNPolicy.pretrained("paper-k2-area-dagger")
    folded = GNNPolicy(fold_gain(policy.model, policy.action_gain), action_gain=1.0)
    sim = CoverageSim(SHORT, n_envs=3)
    sim.reset(seeds=[2_000_000, 2_000_001, 2_000_002])
    policy.reset_batch(sim)
    folded.reset_batch(sim)
    np.testing.assert_allclose(folded.act_batch(sim), policy.act_batch(sim), rtol=1e-5, atol=1e-6)
    mu = torch.tensor([[3.0, 4.0], [0.3, 0.4]])
    assert torch.allclose(limit_speed(mu, 1.0), torch.tensor([[0.6, 0.8], [0.3, 0.4]]))


@pytest.mark.slow
def test_short_fine_tuning_improves_a_weakened_policy(tmp_path):
    """The area-offset model with its outputs scaled down to a tenth of its shipped gain (robots
    crawl): 8 PPO iterations of 32 episodes raise its validation J by a real margin."""
    policy = GNNPolicy.pretrained("paper-k2-area-dagger")
    weak = fold_gain(policy.model, 0.3)
    config = RLConfig(num_envs=32, iterations=8, epochs=4, minibatch=128, lr=3e-3, critic_lr=3e-3, init_std=0.5,
                      entropy_coef=0.0, critic_warmup=1, eval_every=4, validation_seeds=(2_000_000, 32),
                      first_seed=1_100_000, threads=1)
    result = train_ppo(weak, SHORT, config, log_csv=tmp_path / "log.csv", levels={"Lloyd": 0.0}, progress=False)
    start = result.history[0]["validation_final_reward"]
    seeds = range(2_000_000, 2_000_032)
    strong = float(final_rewards(GNNPolicy(fold_gain(policy.model, policy.action_gain)), SHORT, seeds).mean())
    assert result.best_iteration > 0
    # at least a third of the way from the weakened policy to the shipped one
    assert result.best_validation > start + (strong - start) / 3, (start, result.best_validation, strong)
    rows = list(csv.DictReader(open(tmp_path / "log.csv")))
    assert len(rows) == 9 and float(rows[-1]["update_samples_per_s"]) > 0
    path = save_checkpoint(tmp_path / "rl.pt", result.model,
                           rl_metadata(SHORT, result, config, "test", None, None, 0.3))
    model, metadata = load_checkpoint(path, expected_config=SHORT)  # torch.load(weights_only=True)
    assert metadata["action_gain"] == 1.0 and metadata["training"]["num_envs"] == 32
    assert GNNPolicy.from_checkpoint(path).action_gain == 1.0


def test_robot_credit_run_has_a_per_robot_critic(tmp_path):
    """A tiny run with credit="robot" writes a checkpoint that loads with weights_only, and its
    critic (from the state file) gives each robot its own value."""
    from coverage_env.torchrl_env import CoverageTorchRLEnv
    from imitation.rl import StateCritic
    from policies.gnn import CoverageGNN, GNNConfig

    env_config = CoverageConfig(max_cycles=8)
    torch.manual_seed(0)
    config = RLConfig(num_envs=4, iterations=2, minibatch=16, epochs=2, credit="robot", eval_every=2,
                      validation_seeds=(2_000_000, 4), threads=1)
    state_path = tmp_path / "rl.state.pt"
    result = train_ppo(CoverageGNN(GNNConfig(k_hops=2)), env_config, config, state_path=state_path,
                       levels={"Lloyd": 0.0}, progress=False)
    assert [row["iteration"] for row in result.history] == [0, 1, 2]
    path = save_checkpoint(tmp_path / "rl.pt", result.model,
                           rl_metadata(env_config, result, config, "test", None, None, 1.0))
    _, metadata = load_checkpoint(path, expected_config=env_config)  # torch.load(weights_only=True)
    assert metadata["training"]["credit"] == "robot"
    env = CoverageTorchRLEnv(env_config, num_envs=2)
    critic = StateCritic(env.state_size, env.n_robots, config.critic_hidden, per_robot=True)
    critic.load_state_dict(torch.load(state_path, weights_only=True)["critic"])
    values = critic(env.reset_with_seeds([2_000_000, 2_000_001])["state"])
    assert values.shape == (2, env.n_robots, 1)
    assert len(torch.unique(values[0])) == env.n_robots
    with pytest.raises(ValueError, match="RLConfig.credit='robots': must be 'team' or 'robot'"):
        RLConfig(credit="robots")


def test_diverging_run_raises(tmp_path):
    policy = GNNPolicy.pretrained("paper-k2")
    config = RLConfig(num_envs=4, iterations=2, minibatch=64, lr=1e30, critic_lr=1e30, critic_warmup=0,
                      validation_seeds=(2_000_000, 4), threads=1)
    with pytest.raises(TrainingDiverged):
        train_ppo(policy.model, SHORT, config, levels={"Lloyd": 0.0}, progress=False)


def _command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "imitation", "rl", "--out", str(out), "--max-cycles", "8", "--num-envs", "4",
            "--iterations", "6", "--minibatch", "16", "--epochs", "2", "--validation-episodes", "4", "--eval-every", "2",
            "--threads", "1", "--log", str(out.with_suffix(".csv")), *extra]


@pytest.mark.slow
def test_resume_after_sigkill_gives_the_uninterrupted_result(tmp_path):
    """A run killed (SIGKILL) after a few iterations and resumed with --resume ends with the weights
    of the same run in one go (here through the API, as the CLI builds it)."""
    from policies.gnn import CoverageGNN, GNNConfig

    threads = torch.get_num_threads()
    torch.manual_seed(0)
    model = CoverageGNN(GNNConfig(k_hops=2))
    config = RLConfig(num_envs=4, iterations=6, minibatch=16, epochs=2, validation_seeds=(2_000_000, 4), eval_every=2,
                      threads=1)
    try:
        straight = train_ppo(model, CoverageConfig(max_cycles=8), config, progress=False)
    finally:
        torch.set_num_threads(threads)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    killed = tmp_path / "b" / "m.pt"
    process = subprocess.Popen(_command(killed), env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
    log = killed.with_suffix(".csv")
    deadline = time.time() + 120
    while time.time() < deadline and process.poll() is None:
        if log.exists() and len(log.read_text().splitlines()) >= 4 and killed.with_suffix(".state.pt").exists():
            break
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not killed.exists(), "the run ended before it was killed"
    subprocess.run(_command(killed, "--resume"), check=True, env=env, cwd=ROOT, capture_output=True, timeout=120)
    resumed, metadata = load_checkpoint(killed)
    reference = {k: v for k, v in straight.model.state_dict().items()}
    assert all(torch.equal(v, reference[k]) for k, v in resumed.state_dict().items())
    rows = list(csv.DictReader(open(log)))
    assert [int(r["iteration"]) for r in rows] == list(range(7))
    assert not [p for p in killed.parent.iterdir() if ".tmp-" in p.name]
