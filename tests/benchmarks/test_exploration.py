"""`benchmarks.exploration` against cases whose answers are known without it."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.__main__ import main
from benchmarks.exploration import ExplorationRecord, cost_by_unsensed_peaks, explore
from coverage_env.config import CoverageConfig
from coverage_env.sim import CoverageSim
from policies import ExpertPolicy

SEEDS = list(range(40, 52))


class StandStill:
    def reset_batch(self, sim):
        pass

    def act_batch(self, sim):
        return np.zeros_like(sim.positions)


class Shuttle:
    """Every robot moves +x then -x by 0.5, alternately: every pair of moves reverses."""

    def reset_batch(self, sim):
        self.sign = 1.0

    def act_batch(self, sim):
        actions = np.zeros_like(sim.positions)
        actions[..., 0] = 0.5 * self.sign
        self.sign = -self.sign
        return actions


def _initially_sensed(config, seeds):
    sim = CoverageSim(config, n_envs=len(seeds))
    sim.reset(seeds=seeds)
    gaps = np.linalg.norm(sim.means[:, :, None, :] - sim.positions[:, None, :, :], axis=-1)
    return (gaps.min(-1) <= config.sensing_radius).sum(-1)


def test_robots_that_stand_still_sense_only_what_they_start_near():
    config = CoverageConfig()
    record = explore(StandStill(), config, SEEDS)
    np.testing.assert_array_equal(record.never_sensed, config.n_peaks - _initially_sensed(config, SEEDS))
    np.testing.assert_array_equal(record.sensed_then_left, 0)
    np.testing.assert_array_equal(record.path_length, 0.0)
    np.testing.assert_array_equal(record.net_displacement, 0.0)
    assert np.isnan(record.reversals).all()


def test_a_shuttle_reverses_every_move_and_goes_nowhere():
    # Wide enough that no robot meets a wall while shuttling.
    config = CoverageConfig(init_spread=1.0)
    record = explore(Shuttle(), config, SEEDS)
    np.testing.assert_allclose(record.reversals, 1.0)
    np.testing.assert_allclose(record.path_length, 0.5 * config.max_cycles)
    np.testing.assert_allclose(record.net_displacement, 0.0, atol=1e-12)


def test_the_expert_drives_nearly_straight():
    record = explore(ExpertPolicy(n_runs=4), CoverageConfig(), SEEDS)
    np.testing.assert_array_equal(record.reversals[~np.isnan(record.reversals)], 0.0)
    # Straight to the goal, except where the Hungarian assignment swaps two robots' goals.
    assert (record.path_length >= record.net_displacement - 1e-9).all()
    np.testing.assert_allclose(record.path_length, record.net_displacement, rtol=0.02)
    assert (record.sensed_then_left <= CoverageConfig().n_peaks - record.never_sensed).all()


def test_cost_shares_split_the_total_cost_by_peaks_never_sensed():
    record = ExplorationRecord(
        final_rewards=np.array([-1.0, -3.0, -6.0, -10.0]), never_sensed=np.array([0, 2, 0, 3]),
        sensed_then_left=np.zeros(4, int), path_length=np.zeros(4), net_displacement=np.zeros(4),
        reversals=np.zeros(4),
    )
    rows = cost_by_unsensed_peaks(record)
    assert [row["never_sensed"] for row in rows] == [0, 2, 3]
    assert [row["episodes"] for row in rows] == [2, 1, 1]
    assert [row["mean_final_reward"] for row in rows] == pytest.approx([-3.5, -3.0, -10.0])
    assert [row["cost_share"] for row in rows] == pytest.approx([0.35, 0.15, 0.5])


def test_explore_refuses_a_user_density():
    config = CoverageConfig(density=np.ones((80, 400)))
    with pytest.raises(ValueError, match="mixture peaks"):
        explore(StandStill(), config, [0])


def test_command_prints_the_split(capsys):
    main(["exploration", "--policy", "paper-k2-dagger", "--episodes", "3", "--first-seed", "2000000"])
    printed = capsys.readouterr().out
    assert "peaks never sensed per episode" in printed and "reversing moves" in printed and "cost share" in printed
