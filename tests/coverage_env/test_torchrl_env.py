"""The batched TorchRL env (`coverage_env.torchrl_env`): specs and TorchRL's multi-agent layout,
bit-for-bit agreement with single envs, map observations, partial reset, seeding, auto-reset in a
collector, per-robot and scaled rewards, rendering."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl")
import torch  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from coverage_env.config import CoverageConfig  # noqa: E402
from coverage_env.env import CoverageEnv  # noqa: E402
from coverage_env.sim import CoverageSim  # noqa: E402
from coverage_env.torchrl_env import GROUP, CoverageTorchRLEnv  # noqa: E402

CONFIG = CoverageConfig(max_cycles=6, reward_mode="delta")
#: CoverageControl's task in miniature (128², 6 robots, sensor 16, window 48) with 8 x 8 map observations.
MAPS_CONFIG = CoverageConfig.coveragecontrol(
    obs_mode="maps", width=128.0, length=128.0, n_robots=6, n_peaks=6, sigma_range=(6.0, 9.0), sensor_size=16.0,
    comm_radius=40.0, local_map_size=48.0, max_speed=3.0, max_cycles=4, obs_map_size=8)


def test_check_env_specs_and_layout():
    env = CoverageTorchRLEnv(CONFIG, num_envs=3)
    check_env_specs(env, seed=0)
    td = env.reset()
    n = CONFIG.n_robots
    assert td[GROUP, "observation"].shape == (3, n, 3) and td[GROUP, "area_offsets"].shape == (3, n, 2)
    assert td["adjacency"].shape == (3, n, n) and td["adjacency"].dtype == torch.bool
    assert td["positions"].shape == (3, n, 2) and td["state"].shape == (3, env.state_size)
    assert env.full_action_spec[GROUP, "action"].shape == (3, n, 2)
    assert env.full_reward_spec[GROUP, "reward"].shape == (3, n, 1)
    assert set(env.done_keys) == {"done", "terminated", "truncated"}  # VmasEnv's: top level only
    assert GROUP == "robot" and env.n_agents == n and env.group_map == {"robot": [f"robot_{i}" for i in range(n)]}
    assert td[GROUP].get("maps", None) is None
    check_env_specs(CoverageTorchRLEnv(CONFIG, num_envs=2, area_offsets=False), seed=1)


def test_batched_rollout_equals_single_sims_bit_for_bit():
    b, seed = 4, 123
    env = CoverageTorchRLEnv(CONFIG, num_envs=b)
    env.set_seed(seed)
    td = env.reset()
    singles = [CoverageSim(CONFIG, n_envs=1) for _ in range(b)]
    for i, sim in enumerate(singles):
        sim.reset(seeds=[seed + i])
    pz = CoverageEnv(config=CONFIG)
    observations, _ = pz.reset(seed=seed + 2)
    rng = np.random.default_rng(0)
    for t in range(CONFIG.max_cycles):
        for i, sim in enumerate(singles):
            assert np.array_equal(td[GROUP, "observation"][i].numpy(), sim.features()[0])
            assert np.array_equal(td[GROUP, "area_offsets"][i].numpy(), sim.area_offsets()[0])
            assert np.array_equal(td["positions"][i].numpy(), sim.positions[0])
            assert np.array_equal(td["adjacency"][i].numpy(), sim.moments.adjacency[0])
            assert td["coverage"][i, 0].item() == sim.reward[0]
        assert np.array_equal(td[GROUP, "observation"][2].numpy(), np.stack([observations[a] for a in pz.possible_agents]))
        actions = rng.uniform(-1.5, 1.5, size=(b, CONFIG.n_robots, 2)).astype(np.float32)
        td[GROUP, "action"] = torch.from_numpy(actions)
        out = env.step(td)["next"]
        for i, sim in enumerate(singles):
            reward = sim.step(actions[i][None].astype(np.float64))
            assert torch.equal(out[GROUP, "reward"][i], torch.full((CONFIG.n_robots, 1), np.float32(reward[0])))
            assert out["done"][i, 0].item() == bool(sim.truncated()[0]) == (t == CONFIG.max_cycles - 1)
            assert not out["terminated"][i].any()
        observations, rewards, _, _, _ = pz.step(dict(zip(pz.possible_agents, actions[2])))
        assert np.float32(rewards["robot_0"]) == out[GROUP, "reward"][2, 0, 0].item()
        td = out.clone()
    for i, sim in enumerate(singles):
        assert np.array_equal(td["positions"][i].numpy(), sim.positions[0])


def test_maps_spec_and_agreement_with_sim_and_pettingzoo():
    b, seed, n, size = 3, 5, MAPS_CONFIG.n_robots, MAPS_CONFIG.obs_map_size
    env = CoverageTorchRLEnv(MAPS_CONFIG, num_envs=b)
    check_env_specs(env, seed=0)
    spec = env.observation_spec[GROUP, "maps"]
    assert spec.shape == (b, n, 5, size, size) and spec.dtype == torch.float32
    pz = CoverageEnv(config=MAPS_CONFIG)
    box = pz.observation_space("robot_0")["maps"]
    assert np.array_equal(spec.space.low[1, 2].numpy(), box.low) and np.array_equal(spec.space.high[0, 4].numpy(), box.high)
    env.set_seed(seed)
    td = env.reset()
    sim = CoverageSim(MAPS_CONFIG, n_envs=b)
    sim.reset(seeds=[seed + i for i in range(b)])
    observations, _ = pz.reset(seed=seed)
    rng = np.random.default_rng(1)
    for _ in range(MAPS_CONFIG.max_cycles):
        maps = td[GROUP, "maps"]
        assert maps.dtype == torch.float32 and maps[:, :, 0].max() > 0 and maps[:, :, 1:3].abs().max() > 0
        assert np.array_equal(maps.numpy(), sim.map_observations())
        assert np.array_equal(maps[0].numpy(), np.stack([observations[a]["maps"] for a in pz.possible_agents]))
        assert np.array_equal(td[GROUP, "observation"][0].numpy(), np.stack([observations[a]["features"] for a in pz.possible_agents]))
        actions = rng.uniform(-4.0, 4.0, size=(b, n, 2)).astype(np.float32)
        td[GROUP, "action"] = torch.from_numpy(actions)
        td = env.step(td)["next"].clone()
        sim.step(actions)
        observations, _, _, _, _ = pz.step(dict(zip(pz.possible_agents, actions[0])))
    assert np.array_equal(td[GROUP, "maps"].numpy(), sim.map_observations())


def test_maps_lie_within_their_spec():
    """The maps of a rollout lie within the spec's bounds (`CoverageSim.map_bounds`, the PettingZoo Box)."""
    env = CoverageTorchRLEnv(MAPS_CONFIG, num_envs=3, area_offsets=False)
    env.set_seed(5)
    spec = env.observation_spec[GROUP, "maps"]
    rollout = env.rollout(MAPS_CONFIG.max_cycles)
    for maps in (rollout[:, t][GROUP, "maps"] for t in range(MAPS_CONFIG.max_cycles)):
        assert spec.is_in(maps)
    assert spec.is_in(rollout[:, -1]["next", GROUP, "maps"])


def test_outputs_share_no_memory():
    """Every tensor of a step's output has its own memory, which later steps and resets leave alone."""
    env = CoverageTorchRLEnv(CONFIG, num_envs=3)
    env.set_seed(3)
    td = env.reset()
    td[GROUP, "action"] = torch.full((3, CONFIG.n_robots, 2), 0.4)
    out = env.step(td)["next"]
    leaves = {key: out.get(key) for key in out.keys(include_nested=True, leaves_only=True)}
    storages = [tensor.untyped_storage().data_ptr() for tensor in leaves.values()]
    assert len(set(storages)) == len(storages)
    kept = {key: tensor.clone() for key, tensor in leaves.items()}
    env.reset(out.clone().set("_reset", torch.tensor([[True], [False], [False]])))
    td = td.exclude("next")
    for _ in range(2):
        td = env.step_mdp(env.step(td))
    for key, tensor in leaves.items():
        assert torch.equal(tensor, kept[key]), key


def test_seeds_independent_of_batch_size_and_reset_with_seeds():
    small, large = CoverageTorchRLEnv(CONFIG, num_envs=1), CoverageTorchRLEnv(CONFIG, num_envs=5)
    large.set_seed(40)
    big = large.reset()
    small.set_seed(43)
    one = small.reset()
    assert torch.equal(big["positions"][3], one["positions"][0])
    again = large.reset_with_seeds([43, 0, 1, 2, 3])
    assert torch.equal(again["positions"][0], one["positions"][0])
    with pytest.raises(ValueError):
        large.reset_with_seeds([1, 2])


def test_partial_reset_only_touches_masked_envs():
    env = CoverageTorchRLEnv(CONFIG, num_envs=3)
    env.set_seed(7)
    td = env.reset()
    for _ in range(2):
        td[GROUP, "action"] = torch.full((3, CONFIG.n_robots, 2), 0.5)
        td = env.step_mdp(env.step(td))
    before = td["positions"].clone()
    # as a collector does: the current data with the mask (TorchRL keeps the unmasked rows of it)
    fresh = env.reset(td.clone().set("_reset", torch.tensor([[False], [True], [False]])))
    assert env.sim.steps.tolist() == [2, 0, 2]
    assert torch.equal(fresh["positions"][[0, 2]], before[[0, 2]])
    # env 1 started its next episode from its own generator: the second episode of seed 8
    reference = CoverageSim(CONFIG, n_envs=1)
    reference.reset(seeds=[8])
    reference.reset()
    assert np.array_equal(fresh["positions"][1].numpy(), reference.positions[0])


def test_collector_auto_resets_finished_episodes():
    from torchrl.collectors import Collector

    b, horizon = 2, CONFIG.max_cycles
    env = CoverageTorchRLEnv(CONFIG, num_envs=b, area_offsets=False)
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=b * 2 * horizon, total_frames=b * 2 * horizon)
    data = next(iter(collector))
    collector.shutdown()
    assert data.shape == (b, 2 * horizon)
    done = data["next", "done"][..., 0]
    assert done[:, horizon - 1].all() and done.sum() == 2 * b
    # after the end, the next episode of env i is the second one of seed i
    for i in range(b):
        reference = CoverageSim(CONFIG, n_envs=1)
        reference.reset(seeds=[i])
        assert np.array_equal(data["positions"][i, 0].numpy(), reference.positions[0])
        reference.reset()
        assert np.array_equal(data["positions"][i, horizon].numpy(), reference.positions[0])


def test_bad_actions_are_refused():
    env = CoverageTorchRLEnv(CONFIG, num_envs=2)
    td = env.reset()
    td[GROUP, "action"] = torch.full((2, CONFIG.n_robots, 2), float("nan"))
    with pytest.raises(ValueError, match="not finite"):
        env.step(td)


@pytest.mark.parametrize("reward_mode", ["delta", "coverage"])
def test_robot_rewards_are_each_cells_term_and_sum_to_the_team_reward(reward_mode):
    """With ``robot_rewards=True`` robot i's reward is its own cell's term (-(cost_i(t) - cost_i(t-1))
    or -cost_i(t)), also after a partial reset, and the robots' rewards sum to the team reward of the
    default env stepped alike."""
    config = CONFIG.replace(reward_mode=reward_mode)
    robots = CoverageTorchRLEnv(config, num_envs=3, robot_rewards=True)
    check_env_specs(robots, seed=0)
    team = CoverageTorchRLEnv(config, num_envs=3)
    robots.set_seed(11)
    team.set_seed(11)
    td, td_team = robots.reset(), team.reset()
    previous = team.sim.moments.cost.copy()
    rng = np.random.default_rng(2)
    for t in range(5):
        if t == 3:  # env 1 starts its next episode: its next delta is from the new start
            mask = torch.tensor([[False], [True], [False]])
            td, td_team = robots.reset(td.clone().set("_reset", mask)), team.reset(td_team.clone().set("_reset", mask))
            previous[1] = team.sim.moments.cost[1]
        actions = torch.from_numpy(rng.uniform(-1.5, 1.5, size=(3, config.n_robots, 2)).astype(np.float32))
        td[GROUP, "action"], td_team[GROUP, "action"] = actions, actions.clone()
        out, out_team = robots.step(td)["next"], team.step(td_team)["next"]
        assert torch.equal(out["positions"], out_team["positions"])
        cost = team.sim.moments.cost
        expected = previous - cost if reward_mode == "delta" else -cost
        reward = out[GROUP, "reward"]
        assert reward.shape == (3, config.n_robots, 1) and reward.dtype == torch.float32
        assert torch.equal(reward[..., 0], torch.from_numpy(expected.astype(np.float32)))
        total = reward[..., 0].double().sum(-1)
        team_reward = out_team[GROUP, "reward"][:, 0, 0].double()
        tolerance = 4 * config.n_robots * np.finfo(np.float32).eps * reward.abs().max().item()
        np.testing.assert_allclose(total.numpy(), team_reward.numpy(), rtol=1e-6, atol=tolerance)
        np.testing.assert_allclose(expected.sum(-1), team.sim.rewards(), rtol=0, atol=1e-9)
        previous = cost.copy()
        td, td_team = out.clone(), out_team.clone()


def test_group_argument_names_every_group_entry():
    env = CoverageTorchRLEnv(CONFIG, num_envs=2, group="agents")
    check_env_specs(env, seed=0)
    assert env.group_map == {"agents": [f"robot_{i}" for i in range(CONFIG.n_robots)]}
    assert env.action_key == ("agents", "action") and env.reward_key == ("agents", "reward")
    assert set(env.observation_spec.keys()) == {"agents", "adjacency", "positions", "state", "coverage"}
    for bad in ("", "done", "state", 3):
        with pytest.raises(ValueError, match="group="):
            CoverageTorchRLEnv(CONFIG, num_envs=1, group=bad)


def test_reward_scale_scales_team_and_robot_rewards():
    """``reward_scale`` multiplies the reward of both reward forms, and leaves J ("coverage") alone."""
    actions = torch.from_numpy(np.random.default_rng(3).uniform(-1, 1, (2, CONFIG.n_robots, 2)).astype(np.float32))
    outs = {}
    for scale in (1.0, 0.1):
        for robot_rewards in (False, True):
            env = CoverageTorchRLEnv(CONFIG, num_envs=2, robot_rewards=robot_rewards, reward_scale=scale)
            env.set_seed(5)
            td = env.reset()
            td[GROUP, "action"] = actions
            outs[scale, robot_rewards] = env.step(td)["next"]
    for robot_rewards in (False, True):
        unscaled, scaled = outs[1.0, robot_rewards], outs[0.1, robot_rewards]
        assert torch.equal(unscaled["coverage"], scaled["coverage"])
        np.testing.assert_allclose(scaled[GROUP, "reward"].numpy(), 0.1 * unscaled[GROUP, "reward"].numpy(), rtol=1e-6)
        assert not torch.equal(scaled[GROUP, "reward"], unscaled[GROUP, "reward"])


def test_render_draws_the_chosen_environment_like_the_pettingzoo_env(monkeypatch):
    """``render(mode="rgb_array", env_index=b)`` is the frame `CoverageEnv.render` draws of the same
    episode, trail included; bad arguments are refused."""
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = CoverageTorchRLEnv(CONFIG, num_envs=3)
    env.set_seed(20)
    td = env.reset()
    first = env.render(mode="rgb_array", env_index=1)  # the trails begin here, at the episode's start
    pz = CoverageEnv(render_mode="rgb_array", config=CONFIG)
    pz.reset(seed=21)
    assert np.array_equal(first, pz.render())
    rng = np.random.default_rng(4)
    for _ in range(3):
        actions = rng.uniform(-1, 1, (3, CONFIG.n_robots, 2)).astype(np.float32)
        td[GROUP, "action"] = torch.from_numpy(actions)
        td = env.step_mdp(env.step(td))
        pz.step(dict(zip(pz.possible_agents, actions[1])))
        frame = env.render(mode="rgb_array", env_index=1, agent_index_focus=None)  # VmasEnv's call
        assert frame.shape == first.shape and frame.dtype == np.uint8
        assert np.array_equal(frame, pz.render())
    assert not np.array_equal(env.render(env_index=0), frame)
    for kwargs, match in (({"mode": "ansi"}, "mode="), ({"env_index": 3}, "env_index="),
                          ({"env_index": True}, "env_index="), ({"agent_index_focus": 0}, "agent_index_focus=")):
        with pytest.raises(ValueError, match=match):
            env.render(**kwargs)
    env.close()
