"""Lloyd and expert baselines, and the episode loops: `policies.rollout` and the evaluation (issue: baselines)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.evaluate import evaluate, evaluate_env
from coverage_env import CoverageEnv
from coverage_env.config import CoverageConfig
from coverage_env.sim import CoverageSim
from policies import ExpertPolicy, LloydPolicy
from policies.rollout import rollout


def test_lloyd_full_information_reaches_a_centroidal_configuration_monotonically():
    config = CoverageConfig(sensing_radius=math.inf, max_speed=1e6, max_cycles=200)
    sim = CoverageSim(config, n_envs=4)
    sim.reset(seeds=[1, 2, 3, 4])
    policy = LloydPolicy()
    policy.reset_batch(sim)
    previous = sim.reward.copy()
    for _ in range(200):
        sim.step(policy.act_batch(sim))
        assert np.all(sim.reward >= previous - 1e-9 * np.abs(previous)), "J decreased during Lloyd descent"
        previous = sim.reward.copy()
    gap = np.linalg.norm(sim.positions - sim.moments.centroid, axis=-1).max()
    assert gap < 1e-2


def test_lloyd_reads_only_the_observation():
    policy = LloydPolicy(gain=0.5)
    policy.max_speed = 1.0
    observations = {"robot_0": np.array([0.4, -0.2, 0.3], np.float32), "robot_1": np.array([-4.0, 0.0, 0.1], np.float32)}
    actions = policy.act(observations, infos={})
    np.testing.assert_allclose(actions["robot_0"], [-0.2, 0.1], rtol=1e-6)
    np.testing.assert_allclose(actions["robot_1"], [1.0, 0.0], rtol=1e-6)
    gradient = LloydPolicy(mode="gradient")
    gradient.max_speed = 10.0
    np.testing.assert_allclose(gradient.act(observations, {})["robot_0"], [-0.24, 0.12], rtol=1e-5)


def test_lloyd_rejects_bad_arguments():
    with pytest.raises(ValueError, match="mode"):
        LloydPolicy(mode="fast")
    with pytest.raises(ValueError, match="gain"):
        LloydPolicy(gain=0)


def test_expert_keeps_the_best_run_by_reward_not_the_first():
    env = CoverageEnv()
    expert = ExpertPolicy()
    not_first = 0
    for seed in range(6):
        env.reset(seed=seed)
        plan = expert.plan(env.oracle(), env.config.n_robots)
        assert plan.best_run == int(np.argmax(plan.run_rewards))
        np.testing.assert_allclose(env.oracle().coverage_reward(plan.goals), plan.run_rewards.max(), rtol=1e-12)
        np.testing.assert_array_equal(plan.goals, plan.run_configurations[plan.best_run])
        not_first += plan.best_run != 0
    assert not_first > 0, "every plan kept run 0: the test would not tell best from first"


@pytest.mark.slow
def test_expert_reaches_its_plan_and_beats_lloyd_on_the_paper_config():
    config = CoverageConfig()
    seeds = range(500, 600)
    expert = ExpertPolicy()
    expert_result = evaluate(expert, config, seeds)
    lloyd_result = evaluate(LloydPolicy(), config, seeds)
    best_of_runs = np.array([plan.run_rewards.max() for plan in expert.plans])
    assert np.all(expert_result.final_rewards >= best_of_runs - 1e-6 * np.abs(best_of_runs))
    assert np.mean(expert_result.final_rewards > lloyd_result.final_rewards) >= 0.95
    assert expert_result.final_rewards.mean() > -1.5


def test_expert_labels_any_state_by_reassigning_from_current_positions():
    env = CoverageEnv()
    env.reset(seed=3)
    expert = ExpertPolicy(n_runs=4)
    expert.reset(env)
    goals = expert.plans[0].goals
    shuffled = goals[::-1] + 0.01
    actions = expert.controls(shuffled, goals)
    np.testing.assert_allclose(actions, -0.01, atol=1e-6)


@pytest.mark.parametrize("policy_factory", [LloydPolicy, lambda: ExpertPolicy(n_runs=4)])
def test_pettingzoo_loop_and_batched_path_agree(policy_factory):
    config = CoverageConfig(max_cycles=20)
    seeds = [7, 8, 9]
    batched = evaluate(policy_factory(), config, seeds)
    looped = evaluate_env(policy_factory(), config, seeds)
    np.testing.assert_allclose(batched.rewards, looped.rewards, rtol=1e-9)
    np.testing.assert_array_equal(batched.peaks, looped.peaks)


def test_rollout_records_the_same_episodes_whatever_the_batch_size():
    config = CoverageConfig(max_cycles=8)
    names = ("reward", "peaks", "positions", "features", "adjacency", "actions", "means", "density")
    whole = rollout(ExpertPolicy(n_runs=2), config, [3, 4, 5], record=names)
    split = rollout(ExpertPolicy(n_runs=2), config, [3, 4, 5], record=names, batch_size=2)
    assert whole.keys() == split.keys() == {*names, "seeds"}
    for name in whole:
        np.testing.assert_array_equal(whole[name], split[name], err_msg=name)
    assert whole["positions"].shape == (3, 9, 10, 2) and whole["actions"].shape == (3, 8, 10, 2)
    assert whole["features"].dtype == np.float32 and whole["adjacency"].dtype == np.bool_
    np.testing.assert_array_equal(whole["reward"], evaluate_env(ExpertPolicy(n_runs=2), config, [3, 4, 5]).rewards)


class StandStill:
    def reset_batch(self, sim):
        pass

    def act_batch(self, sim):
        return np.zeros_like(sim.positions)


def test_rollout_labels_the_states_a_driver_visits_without_moving_a_robot():
    config = CoverageConfig(max_cycles=4)
    labelled = rollout(StandStill(), config, [6, 7], record=("positions", "actions"),
                       labeler=ExpertPolicy(n_runs=2))
    assert (labelled["positions"] == labelled["positions"][:, :1]).all()  # the driver stood still
    sim = CoverageSim(config, n_envs=2)
    sim.reset(seeds=[6, 7])
    expert = ExpertPolicy(n_runs=2)
    expert.reset_batch(sim)
    for t in range(config.max_cycles):
        np.testing.assert_array_equal(labelled["actions"][:, t], expert.act_batch(sim))
    assert np.abs(labelled["actions"]).max() > 0


def test_rollout_refuses_what_it_cannot_record():
    with pytest.raises(ValueError, match="cannot record"):
        rollout(LloydPolicy(), CoverageConfig(max_cycles=2), [0], record=("velocity",))


def test_every_policy_starts_from_identical_conditions():
    config = CoverageConfig(max_cycles=3)
    lloyd = evaluate(LloydPolicy(), config, [11, 12])
    expert = evaluate(ExpertPolicy(n_runs=2), config, [11, 12])
    np.testing.assert_array_equal(lloyd.rewards[:, 0], expert.rewards[:, 0])


def test_baselines_command_writes_table_and_figure(tmp_path, capsys):
    from benchmarks.__main__ import main

    main(["baselines", "--trials", "3", "--out", str(tmp_path)])
    printed = capsys.readouterr().out
    assert "Lloyd" in printed and "Expert" in printed
    for name in ("summary.json", "final.csv", "per_step.csv", "episodes.json", "reward_vs_time.png"):
        assert (tmp_path / name).stat().st_size > 0
