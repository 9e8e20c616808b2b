"""Smoke tests with the RL libraries people will plug the environments into:
SuperSuit -> Stable-Baselines3, SB3 on the joint Gymnasium env, and TorchRL's PettingZoo wrapper."""

from __future__ import annotations

import copy
import warnings

import gymnasium
import numpy as np
import pytest

import coverage_env
from coverage_env.wrappers import FixedShapeInfos

ENV_ID = "coverage_env/Coverage-v0"


@pytest.fixture(autouse=True)
def _few_threads():
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# ---------------------------------------------------------------------------- SB3
def test_supersuit_sb3_ppo_smoke():
    ss = pytest.importorskip("supersuit")
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    torch.manual_seed(0)
    env = coverage_env.parallel_env(max_cycles=16)
    env.reset(seed=0)  # SuperSuit's SB3 vec env has no seed(); seed the env before vectorizing
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="stable_baselines3")
    assert vec.num_envs == 2 * env.config.n_robots
    assert vec.observation_space.shape == (3,) and vec.action_space.shape == (2,)
    model = sb3.PPO("MlpPolicy", vec, n_steps=64, batch_size=256, n_epochs=2, verbose=0, device="cpu")
    model.learn(total_timesteps=3000)
    assert model.num_timesteps >= 3000
    # the trained policy drives the env
    obs = vec.reset()
    for _ in range(20):
        actions, _ = model.predict(obs, deterministic=True)
        obs, rewards, dones, infos = vec.step(actions)
        assert obs.shape == (vec.num_envs, 3) and np.all(np.isfinite(rewards)) and np.all(rewards <= 0)
    vec.close()


def test_supersuit_dones_at_max_cycles():
    ss = pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    env = coverage_env.parallel_env(max_cycles=5, n_robots=3)
    env.reset(seed=1)
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), 1, num_cpus=0, base_class="stable_baselines3")
    vec.reset()
    done_steps = []
    for t in range(12):
        _, rewards, dones, infos = vec.step(np.zeros((3, 2), dtype=np.float32))
        assert len(set(rewards.tolist())) == 1  # one team reward
        if dones.any():
            assert dones.all()
            done_steps.append(t)
    assert done_steps == [4, 9]


def test_sb3_ppo_on_joint_gymnasium_env():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    env = gymnasium.make(ENV_ID, max_cycles=32)
    model = sb3.PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=2, verbose=0, device="cpu", seed=0)
    model.learn(total_timesteps=1024)
    assert model.num_timesteps >= 1024
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    # SB3's own vectorization of the registered id
    vec = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs={"n_robots": 3, "max_cycles": 8})
    sb3.A2C("MlpPolicy", vec, n_steps=8, verbose=0, device="cpu", seed=0).learn(64)


def _sb3_adapter(**fields):
    pytest.importorskip("stable_baselines3")
    from coverage_env.wrappers import CoverageSB3VecEnv

    return CoverageSB3VecEnv(gymnasium.make_vec(ENV_ID, autoreset_mode="SameStep", **fields))


def test_sb3_adapter_returns_what_dummy_vec_env_returns():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from coverage_env.centralized import CoverageGymEnv

    b, n, T = 3, 3, 4
    ours = _sb3_adapter(num_envs=b, n_robots=n, max_cycles=T)
    theirs = DummyVecEnv([lambda: CoverageGymEnv(n_robots=n, max_cycles=T)] * b)
    assert ours.num_envs == b
    assert (ours.observation_space, ours.action_space) == (theirs.observation_space, theirs.action_space)
    for venv in (ours, theirs):
        venv.seed(5)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    assert ours.reset_infos == theirs.reset_infos
    rng = np.random.default_rng(0)
    for t in range(T):
        actions = rng.uniform(-1, 1, (b, 2 * n)).astype(np.float32)
        ours.step_async(actions)
        theirs.step_async(actions)
        (obs, rewards, dones, infos), (t_obs, t_rewards, t_dones, t_infos) = ours.step_wait(), theirs.step_wait()
        assert rewards.dtype == t_rewards.dtype == np.float32
        np.testing.assert_array_equal(rewards, t_rewards)
        np.testing.assert_array_equal(dones, t_dones)
        assert dones.all() == (t == T - 1)
        if t < T - 1:
            np.testing.assert_array_equal(obs, t_obs)
            assert infos == t_infos
    # the episodes ended: same final infos and terminal observations; new episodes (of other seeds)
    for mine, reference in zip(infos, t_infos):
        np.testing.assert_array_equal(mine.pop("terminal_observation"), reference.pop("terminal_observation"))
        assert mine == reference and mine["TimeLimit.truncated"] is True
    np.testing.assert_array_equal(obs, ours.env.sim.features().reshape(b, -1))
    assert [info["coverage_reward"] for info in ours.reset_infos] == ours.env.sim.reward.tolist()
    np.testing.assert_array_equal(ours.env.sim.steps, 0)


def test_sb3_adapter_refuses_other_autoreset_modes_and_envs():
    pytest.importorskip("stable_baselines3")
    from coverage_env.wrappers import CoverageSB3VecEnv

    with pytest.raises(ValueError, match="needs autoreset_mode=SAME_STEP"):
        CoverageSB3VecEnv(gymnasium.make_vec(ENV_ID, num_envs=2))
    with pytest.raises(TypeError, match="wraps a CoverageVectorEnv, got CoverageGymEnv"):
        CoverageSB3VecEnv(gymnasium.make(ENV_ID).unwrapped)
    with pytest.raises(NotImplementedError, match="env_method"):
        _sb3_adapter(num_envs=2).env_method("reset")


def test_sb3_ppo_on_the_vector_env_adapter():
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize

    T = 8
    venv = VecNormalize(VecCheckNan(VecMonitor(_sb3_adapter(num_envs=8, n_robots=4, max_cycles=T)), raise_exception=True))
    model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=2, verbose=0, device="cpu", seed=0)
    model.learn(total_timesteps=512)
    assert model.num_timesteps == 512
    lengths = [episode["l"] for episode in model.ep_info_buffer]
    assert len(lengths) == 512 // T and set(lengths) == {T}
    mean, _ = evaluate_policy(model, venv, n_eval_episodes=8)
    assert np.isfinite(mean)


# ------------------------------------------------------------------------- TorchRL
def _torchrl():
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    return PettingZooWrapper, check_env_specs


_TORCHRL_INFO_REASON = (
    "torchrl 0.15 PettingZooWrapper._init_env makes an Unbounded spec of torch.as_tensor(value).shape "
    "for every info value and torch.stack()s the specs over the agent group, so every info value must "
    "be numeric with one fixed shape for all agents and steps. CoverageEnv's infos (as its docstring "
    "specifies them) break this twice: "
)


@pytest.mark.xfail(
    strict=True,
    raises=ValueError,
    reason=_TORCHRL_INFO_REASON + "'neighbours' is a list of agent-name strings -> ValueError 'too many dimensions "
    "'str''. Workaround: coverage_env.wrappers.FixedShapeInfos (test_torchrl_check_env_specs).",
)
def test_torchrl_wrapper_raw_env():
    PettingZooWrapper, check_env_specs = _torchrl()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(env=coverage_env.parallel_env(), use_mask=False)
    check_env_specs(env)


@pytest.mark.xfail(
    strict=True,
    raises=RuntimeError,
    reason=_TORCHRL_INFO_REASON + "'displacements' has shape (degree_i, 2), different per agent -> RuntimeError "
    "'Failed to stack tensors within a tensordict under the key displacements'.",
)
def test_torchrl_wrapper_variable_shape_infos():
    PettingZooWrapper, check_env_specs = _torchrl()

    from pettingzoo.utils import BaseParallelWrapper

    class DisplacementsOnly(BaseParallelWrapper):
        def reset(self, seed=None, options=None):
            observations, infos = self.env.reset(seed=seed, options=options)
            return observations, {a: {"displacements": i["displacements"]} for a, i in infos.items()}

        def step(self, actions):
            *rest, infos = self.env.step(actions)
            return (*rest, {a: {"displacements": i["displacements"]} for a, i in infos.items()})

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(env=DisplacementsOnly(coverage_env.parallel_env()), use_mask=False)
    check_env_specs(env)


@pytest.mark.parametrize("use_mask", [False, True])
def test_torchrl_check_env_specs(use_mask):
    PettingZooWrapper, check_env_specs = _torchrl()
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(
            env=FixedShapeInfos(coverage_env.parallel_env(max_cycles=8)), use_mask=use_mask, seed=0, return_state=True
        )
    assert list(env.group_map) == ["robot"] and env.group_map["robot"] == [f"robot_{i}" for i in range(10)]
    check_env_specs(env)
    rollout = env.rollout(20, break_when_any_done=False)
    assert rollout.batch_size == torch.Size([20])
    assert rollout["robot", "observation"].shape == (20, 10, 3)
    assert rollout["state"].shape == (20, 50)
    reward = rollout["next", "robot", "reward"]
    assert reward.shape == (20, 10, 1) and torch.all(reward <= 0)
    assert torch.all(reward == reward[:, :1])  # one team reward
    truncated = rollout["next", "robot", "truncated"].squeeze(-1)
    assert truncated[7].all() and truncated[15].all() and truncated.sum() == 20  # all agents at t = 8, 16


def test_torchrl_dict_observations():
    PettingZooWrapper, check_env_specs = _torchrl()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(
            env=FixedShapeInfos(coverage_env.parallel_env(obs_mode="dict", n_robots=4, max_cycles=6)), use_mask=False
        )
    check_env_specs(env)
    td = env.rollout(8, break_when_any_done=False)
    assert td["robot", "observation", "neighbours"].shape == (8, 4, 6, 2)


def test_fixed_shape_infos_match_the_raw_infos():
    raw = coverage_env.parallel_env()
    wrapped = FixedShapeInfos(coverage_env.parallel_env())
    _, raw_infos = raw.reset(seed=4)
    _, fixed = wrapped.reset(seed=4)
    for agent, info in raw_infos.items():
        rows = [raw.possible_agents.index(name) for name in info["neighbours"]]
        assert np.flatnonzero(fixed[agent]["neighbour_mask"]).tolist() == sorted(rows)
        np.testing.assert_array_equal(fixed[agent]["displacements"][rows], info["displacements"])
        assert fixed[agent]["mass"] == info["mass"]


def test_torchrl_gym_env_by_id():
    """TorchRL's `GymEnv` passes ``frameskip`` to the constructor and drops it on Python's
    "unexpected keyword argument" `TypeError`, doing the frame skip itself."""
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(ENV_ID, n_robots=3, max_cycles=5)
    check_env_specs(env)
    env.set_seed(0)
    rollout = env.rollout(12, break_when_any_done=False)
    assert rollout["observation"].shape == (12, 9) and rollout["action"].shape == (12, 6)
    assert rollout["next", "truncated"].squeeze(-1).nonzero().flatten().tolist() == [4, 9]
    # the episodes of gymnasium.make's env: set_seed resets with the seed, the rollout resets again
    reference = gymnasium.make(ENV_ID, n_robots=3, max_cycles=5)
    reference.reset(seed=0)
    observation, _ = reference.reset()
    assert np.abs(observation).sum() > 0
    np.testing.assert_array_equal(rollout["observation"][0].numpy(), observation)
    next_observation, reward, *_ = reference.step(rollout["action"][0].numpy())
    np.testing.assert_array_equal(rollout["next", "observation"][0].numpy(), next_observation)
    assert rollout["next", "reward"][0].item() == pytest.approx(reward, rel=1e-6)


def test_torchrl_gym_wrapper_refuses_next_step_autoreset():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper

    with pytest.raises(RuntimeError, match="SAME_STEP or DISABLED"):  # TorchRL's own check
        GymWrapper(gymnasium.make_vec(ENV_ID, num_envs=2))


@pytest.mark.parametrize("mode", ["Disabled", "SameStep"])
def test_torchrl_gym_wrapper_on_make_vec(mode):
    """TorchRL's `GymWrapper` over ``gymnasium.make_vec``: its rollout is the episodes the vector
    env gives when driven by hand, the last observation of each episode in ("next", "observation")
    and the new episode's first in the following step's "observation"."""
    pytest.importorskip("torchrl")
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    b, n, T, steps = 3, 3, 4, 10
    fields = dict(num_envs=b, n_robots=n, max_cycles=T, autoreset_mode=mode)
    vec = gymnasium.make_vec(ENV_ID, **fields)
    env = GymWrapper(vec)
    check_env_specs(env)
    env.set_seed(0)
    start = env.reset()
    reference = copy.deepcopy(vec)  # TorchRL may reset more than once: the reference starts here
    rollout = env.rollout(steps, break_when_any_done=False, auto_reset=False, tensordict=start)
    assert rollout.batch_size == (b, steps)
    done = rollout["next", "done"].squeeze(-1)
    assert done.all(0).nonzero().flatten().tolist() == [T - 1, 2 * T - 1] and done.sum() == 2 * b

    obs = reference.sim.features().reshape(b, -1)
    for t in range(steps):
        np.testing.assert_array_equal(rollout["observation"][:, t].numpy(), obs, err_msg=f"t={t}")
        obs, reward, _, truncated, info = reference.step(rollout["action"][:, t].numpy())
        last = np.stack(info["final_obs"]) if truncated.any() and mode == "SameStep" else obs
        np.testing.assert_array_equal(rollout["next", "observation"][:, t].numpy(), last)
        np.testing.assert_allclose(rollout["next", "reward"][:, t, 0].numpy(), reward, rtol=1e-6)
        if truncated.all():  # TorchRL resets every env with a plain reset (SAME_STEP's new episodes dropped)
            obs, _ = reference.reset()
        elif truncated.any() and mode == "Disabled":
            obs, _ = reference.reset(options={"reset_mask": truncated})


def test_gymnasium_record_video_writes_an_episode(tmp_path):
    pytest.importorskip("pygame")
    pytest.importorskip("moviepy")  # the [render] extra
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gymnasium.make(ENV_ID, render_mode="rgb_array", n_robots=3, max_cycles=6), str(tmp_path / "videos"),
                      episode_trigger=lambda episode: True, name_prefix="coverage")
    env.reset(seed=0)
    truncated = False
    while not truncated:
        *_, truncated, _ = env.step(env.action_space.sample())
    env.close()
    from moviepy import VideoFileClip

    with VideoFileClip(str(tmp_path / "videos" / "coverage-episode-0.mp4")) as clip:
        assert clip.reader.n_frames == 7 and clip.size == [1000, 222]  # the reset and 6 steps, 1000 x 222 frames


def test_torchrl_gym_wrapper_resets_finished_envs_through_reset_mask():
    """Episodes out of step: TorchRL resets only the finished envs, with ``options["reset_mask"]``
    (DISABLED mode), and the others go on."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import step_mdp

    b, n, T, steps = 3, 3, 4, 9
    vec = gymnasium.make_vec(ENV_ID, num_envs=b, n_robots=n, max_cycles=T, autoreset_mode="Disabled")
    env = GymWrapper(vec)
    env.set_seed(1)
    td = step_mdp(env.rand_step(env.reset()))
    td["_reset"] = torch.tensor([[False], [True], [False]])
    td = env.reset(td)
    np.testing.assert_array_equal(vec.sim.steps, [1, 0, 1])
    reference = copy.deepcopy(vec)
    rollout = env.rollout(steps, break_when_any_done=False, auto_reset=False, tensordict=td)
    done = rollout["next", "done"].squeeze(-1)
    assert [row.nonzero().flatten().tolist() for row in done] == [[2, 6], [3, 7], [2, 6]]
    obs = reference.sim.features().reshape(b, -1)
    for t in range(steps):
        np.testing.assert_array_equal(rollout["observation"][:, t].numpy(), obs, err_msg=f"t={t}")
        obs, reward, _, truncated, _ = reference.step(rollout["action"][:, t].numpy())
        np.testing.assert_array_equal(rollout["next", "observation"][:, t].numpy(), obs)
        if truncated.any():
            obs, _ = reference.reset(options={"reset_mask": truncated})
