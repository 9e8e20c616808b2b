"""Third-party MARL code on our envs, in miniature: the TorchRL multi-agent PPO tutorial's loop and
the sota MAPPO/IPPO recipe's collector + DoneTransform + ClipPPOLoss path on `CoverageTorchRLEnv`
(built as the recipes build VmasEnv: only the construction differs), TorchRL's PettingZoo wrapper
giving the native env's group, the registered RL task, and BenchMARL's MAPPO on `CoverageTask`
(where BenchMARL is installed: the ``[benchmarl]`` extra's venv, see docs/marl.md)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pettingzoo
import pytest

import coverage_env

pytest.importorskip("torchrl")
import torch  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement  # noqa: E402
from torchrl.envs import RewardSum, TransformedEnv  # noqa: E402
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type  # noqa: E402
from torchrl.objectives import ClipPPOLoss, ValueEstimators  # noqa: E402

from benchmarks.marl import done_transform, recipe_modules  # noqa: E402
from coverage_env.torchrl_env import CoverageTorchRLEnv  # noqa: E402

FIELDS = dict(coverage_env.RL_FIELDS, n_robots=4, max_cycles=8)
N_ENVS = 4
FRAMES = N_ENVS * FIELDS["max_cycles"]


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _vmas_like_env(num_envs: int, seed: int) -> CoverageTorchRLEnv:
    """What replaces ``VmasEnv(scenario=..., num_envs=..., seed=...)`` in the recipes."""
    env = CoverageTorchRLEnv(num_envs=num_envs, group="agents", **FIELDS)
    env.set_seed(seed)
    return env


def _train(collector, loss_module, expand_done, epochs: int = 2, minibatch: int = 16) -> list[float]:
    """The recipes' loop: GAE, minibatch epochs of the clipped PPO loss; the total loss of each step."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(FRAMES), sampler=SamplerWithoutReplacement(),
                                    batch_size=minibatch)
    optimizer = torch.optim.Adam(loss_module.parameters(), 3e-4)
    losses = []
    for data in collector:
        expand_done(data)
        with torch.no_grad():
            loss_module.value_estimator(data, params=loss_module.critic_network_params,
                                        target_params=loss_module.target_critic_network_params)
        buffer.extend(data.reshape(-1))
        for _ in range(epochs):
            for _ in range(FRAMES // minibatch):
                terms = loss_module(buffer.sample())
                loss = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                optimizer.step()
                optimizer.zero_grad()
                losses.append(loss.item())
        collector.update_policy_weights_()
    collector.shutdown()
    return losses


def test_torchrl_multiagent_ppo_tutorial_loop():
    """The tutorial's pipeline: specs checked, RewardSum, Collector, GAE on done/terminated that the
    loop expands to the reward's shape itself, minibatch ClipPPOLoss; the episode rewards it logs."""
    env = _vmas_like_env(N_ENVS, seed=0)
    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[("agents", "episode_reward")]))
    check_env_specs(env)
    assert env.done_keys == ["done", "terminated", "truncated"] and env.reward_keys == [("agents", "reward")]
    torch.manual_seed(0)
    policy, critic = recipe_modules(env, centralised=True, cells=32)
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2, entropy_coeff=1e-4,
                              normalize_advantage=False)
    loss_module.set_keys(reward=env.reward_key, action=env.action_key, done=("agents", "done"),
                         terminated=("agents", "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.9)
    collector = Collector(env, policy, frames_per_batch=FRAMES, total_frames=2 * FRAMES)
    episode_rewards = []

    def expand_done(data):
        shape = data.get_item_shape(("next", env.reward_key))
        for key in ("done", "terminated"):
            data.set(("next", "agents", key), data.get(("next", key)).unsqueeze(-1).expand(shape))
        done = data.get(("next", "agents", "done"))
        episode_rewards.append(data.get(("next", "agents", "episode_reward"))[done].mean().item())

    losses = _train(collector, loss_module, expand_done)
    assert len(losses) == 2 * 2 * FRAMES // 16 and np.all(np.isfinite(losses))
    assert len(episode_rewards) == 2 and np.all(np.isfinite(episode_rewards))


@pytest.mark.parametrize("centralised", [True, False], ids=["mappo", "ippo"])
def test_sota_mappo_ippo_recipe_path(centralised):
    """``sota-implementations/multiagent/mappo_ippo.py``'s path: Collector with DoneTransform(env.reward_key,
    env.done_keys) as postproc, ClipPPOLoss, then its evaluation: a rollout that renders every step
    with ``env.render(mode="rgb_array", agent_index_focus=None)`` and the return up to the first done."""
    env = _vmas_like_env(N_ENVS, seed=0)
    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[("agents", "episode_reward")]))
    pytest.importorskip("pygame")
    env_test = _vmas_like_env(2, seed=0)
    torch.manual_seed(0)
    policy, critic = recipe_modules(env, centralised=centralised, cells=32)  # the benchmark's, python -m benchmarks marl
    collector = Collector(env, policy, frames_per_batch=FRAMES, total_frames=2 * FRAMES,
                          postproc=done_transform(env.reward_key, env.done_keys))
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2, entropy_coeff=0,
                              normalize_advantage=False)
    loss_module.set_keys(reward=env.reward_key, action=env.action_key, done=("agents", "done"),
                         terminated=("agents", "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=0.9, lmbda=0.9)

    def check_done(data):
        assert data.get(("next", "agents", "done")).shape == data.get(("next", "agents", "reward")).shape
        assert data.get(("next", "agents", "done")).any()  # every env's episode ends within the batch

    losses = _train(collector, loss_module, check_done)
    assert np.all(np.isfinite(losses))

    frames = []

    def rendering_callback(env, td):
        frames.append(env.render(mode="rgb_array", agent_index_focus=None))

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollouts = env_test.rollout(max_steps=FIELDS["max_cycles"], policy=policy, callback=rendering_callback,
                                    break_when_any_done=False)
    assert len(frames) >= FIELDS["max_cycles"] - 1 and frames[0].ndim == 3 and frames[0].dtype == np.uint8
    for rollout in rollouts.unbind(0):
        first_done = rollout.get(("next", "done")).reshape(len(rollout), -1).any(-1).nonzero()[0, 0].item()
        assert first_done == FIELDS["max_cycles"] - 1
        episode_return = rollout[: first_done + 1].get(("next", "agents", "reward")).sum(0).mean().item()
        # the scaled delta J's return: reward_scale (J(p_T) - J(p_0)), every robot the same
        j = rollout.get("coverage")[0, 0].item(), rollout.get(("next", "coverage"))[first_done, 0].item()
        assert episode_return == pytest.approx(FIELDS["reward_scale"] * (j[1] - j[0]), rel=1e-4, abs=1e-5)


def test_pettingzoo_wrapper_gives_the_native_group():
    """TorchRL's PettingZooWrapper over our parallel env and the native env name the group alike, so
    switching routes changes the construction only."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from coverage_env.wrappers import FixedShapeInfos

    wrapped = PettingZooWrapper(env=FixedShapeInfos(coverage_env.parallel_env(**FIELDS)), use_mask=False)
    native = CoverageTorchRLEnv(num_envs=1, **FIELDS)
    assert wrapped.group_map == native.group_map == {"robot": [f"robot_{i}" for i in range(FIELDS["n_robots"])]}
    assert native.n_agents == FIELDS["n_robots"]
    assert wrapped.observation_spec["robot", "observation"].shape == native.observation_spec["robot", "observation"].shape[1:]
    assert wrapped.full_action_spec[native.action_key].shape == native.full_action_spec[native.action_key].shape[1:]
    assert wrapped.reward_key == native.reward_key


def test_registered_rl_task_has_the_scaled_delta_reward():
    gym_env = gymnasium.make(coverage_env.RL_ID)
    assert gym_env.unwrapped.config.reward_mode == "delta" and gym_env.unwrapped.config.reward_scale == 0.1
    env = pettingzoo.make("parallel", coverage_env.RL_ID, n_robots=3)
    env.reset(seed=4)
    j0 = env.coverage_reward
    _, rewards, _, _, _ = env.step({agent: np.array([0.5, 0.5], dtype=np.float32) for agent in env.agents})
    assert rewards["robot_0"] == pytest.approx(0.1 * (env.coverage_reward - j0), rel=1e-12)


@pytest.mark.parametrize("bad", [0.0, -0.1, float("inf"), float("nan"), "0.1"])
def test_reward_scale_must_be_a_finite_positive_number(bad):
    from coverage_env.config import CoverageConfig

    with pytest.raises(ValueError, match="reward_scale"):
        CoverageConfig(reward_scale=bad)


# ----------------------------------------------------------------------------------- BenchMARL
def test_benchmarl_mappo_runs_on_the_coverage_task(tmp_path):
    """BenchMARL's MAPPO experiment on `CoverageTask.COVERAGE_RL` (MLP actor, MLP critic on the env's
    state): two iterations and an evaluation; BenchMARL reads the env's group, specs and horizon."""
    pytest.importorskip("benchmarl")
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from coverage_env.benchmarl_task import CoverageTask

    task = CoverageTask.COVERAGE_RL.get_from_yaml()
    assert task.config == coverage_env.RL_FIELDS
    task = CoverageTask.COVERAGE_RL.get_task(config=FIELDS)
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters, config.max_n_frames = 2, None
    config.on_policy_collected_frames_per_batch, config.on_policy_n_envs_per_worker = FRAMES, N_ENVS
    config.on_policy_n_minibatch_iters, config.on_policy_minibatch_size = 2, 16
    config.evaluation, config.evaluation_interval, config.evaluation_episodes = True, FRAMES, 2
    config.render, config.loggers, config.save_folder = False, ["csv"], str(tmp_path)
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=config)
    env = experiment.test_env
    assert task.group_map(env) == {"robot": [f"robot_{i}" for i in range(FIELDS["n_robots"])]}
    assert task.max_steps(env) == FIELDS["max_cycles"] and "state" in task.state_spec(env).keys()
    experiment.run()
    assert experiment.n_iters_performed == 2 and experiment.total_frames == 2 * FRAMES
    returns = list(tmp_path.rglob("eval_reward_episode_reward_mean.csv"))
    assert returns and all(np.isfinite(float(line.split(",")[1])) for line in returns[0].read_text().split())


def test_benchmarl_task_refuses_what_it_cannot_build():
    pytest.importorskip("benchmarl")
    from coverage_env.benchmarl_task import CoverageTask

    task = CoverageTask.COVERAGE.get_task(config={"reward_mode": "dense"})
    with pytest.raises(ValueError, match="reward_mode"):
        task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")
    with pytest.raises(ValueError, match="continuous actions only"):
        CoverageTask.COVERAGE.get_task(config={}).get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")


def test_docs_quote_the_marl_results_file():
    """docs/marl.md's MAPPO figures are those of results/marl/results.json."""
    import json
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    results = json.loads((root / "results/marl/results.json").read_text())
    text = (root / "docs/marl.md").read_text()
    assert f"**{results['lloyd_return']:.3f}**" in text
    for entry in results["evaluations"]:
        assert f"| {entry['seconds']:.1f} s | {entry['frames']:,} | {entry['return']:.3f} |" in text
    assert results["beats_lloyd"] and results["settings"]["seconds"] == 300 and results["settings"]["threads"] == 2


def test_benchmarks_marl_command_writes_its_results(tmp_path, capsys):
    """``python -m benchmarks marl`` in miniature: one batch, evaluations before and after it, and
    Lloyd's return on the same episodes, in OUT/results.json; a minibatch larger than a batch is
    refused before any work."""
    import json

    from benchmarks.__main__ import main

    out = tmp_path / "marl"
    common = ["marl", "--num-envs", "2", "--eval-episodes", "2", "--cells", "8", "--threads", "1", "--out", str(out)]
    with pytest.raises(SystemExit) as refusal:
        main(common + ["--minibatch", "129"])
    assert refusal.value.code == 1 and "--minibatch 129" in capsys.readouterr().err and not out.exists()
    main(common + ["--seconds", "0.01", "--minibatch", "64", "--eval-every", "1"])
    results = json.loads((out / "results.json").read_text())
    assert results["task"] == coverage_env.RL_ID and results["frames_per_batch"] == 2 * 64
    assert [entry["frames"] for entry in results["evaluations"]] == [0, 128]
    assert results["best_return"] == max(entry["return"] for entry in results["evaluations"])
    assert results["beats_lloyd"] == (results["best_return"] > results["lloyd_return"])
