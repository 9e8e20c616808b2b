"""Position noise (`CoverageConfig.position_noise`): the robots observe with noisy estimates of
their positions; the world moves, senses and scores with the true ones."""

from __future__ import annotations

import math

import numpy as np
import pytest

import coverage_env
from coverage_env.config import CoverageConfig
from coverage_env.sim import CoverageSim
from policies.cvt import CentralizedCVT, ClairvoyantCVT, DecentralizedCVT
from policies.lloyd import LloydPolicy
from policies.rollout import rollout

#: A small CoverageControl-v0 world (explored maps, square sensor, finite comm range).
SMALL_CC = dict(max_cycles=12, n_robots=12, width=256.0, length=256.0, local_map_size=64.0, sensor_size=16.0,
                comm_radius=64.0, n_peaks=6)


def small_cc(**changes) -> CoverageConfig:
    return CoverageConfig.coveragecontrol(**{**SMALL_CC, **changes})


def _steps(sim: CoverageSim, count: int, seed: int = 0) -> None:
    """`count` steps of fixed pseudo-random actions (independent of any observation)."""
    actions = np.random.default_rng(seed).uniform(-3.0, 3.0, size=(count, sim.n_envs, sim.config.n_robots, 2))
    for action in actions:
        sim.step(action)


@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf, "5", True, None])
def test_invalid_noise_refused(value):
    with pytest.raises(ValueError, match=r"CoverageConfig\.position_noise=.*finite number >= 0"):
        CoverageConfig(position_noise=value)


def test_noise_in_json_only_when_set():
    assert "position_noise" not in CoverageConfig().to_json()
    noisy = CoverageConfig.coveragecontrol(position_noise=5.0)
    assert noisy.to_json()["position_noise"] == 5.0
    assert CoverageConfig.from_json(noisy.to_json()) == noisy


def test_zero_noise_draws_nothing_and_observes_the_truth():
    sim = CoverageSim(small_cc(), n_envs=2)
    sim.reset([3, 4])
    states = [rng.bit_generator.state for rng in sim.rngs]
    _steps(sim, 4)
    assert [rng.bit_generator.state for rng in sim.rngs] == states  # no number drawn per step
    assert sim.estimates is sim.positions and sim.observed is sim.moments


def test_estimates_spread_as_sigma():
    sigma = 5.0
    config = CoverageConfig.coveragecontrol(position_noise=sigma, max_cycles=40)
    sim = CoverageSim(config, n_envs=2)
    sim.reset([11, 12])
    errors, previous = [], None
    for _ in range(20):
        _steps(sim, 1)
        error = sim.estimates - sim.positions
        x0, y0, x1, y1 = sim.domain.bounds
        p = sim.positions
        inside = (p[..., 0] > x0 + 6 * sigma) & (p[..., 0] < x1 - 6 * sigma) & (p[..., 1] > y0 + 6 * sigma) & (
            p[..., 1] < y1 - 6 * sigma)  # far from the walls, where no estimate is clipped
        errors.append(error[inside])
        if previous is not None:
            assert not np.array_equal(error, previous)  # drawn afresh every step
        previous = error
    errors = np.concatenate(errors)
    assert len(errors) > 1000
    assert np.all(np.abs(errors.mean(axis=0)) < 0.1 * sigma)
    assert np.all(np.abs(errors.std(axis=0) / sigma - 1.0) < 0.1)
    assert abs(np.corrcoef(errors.T)[0, 1]) < 0.1
    assert sim.domain.contains(sim.estimates).all()  # clipped to the world


def test_motion_sensing_and_cost_use_the_true_positions():
    clean, noisy = CoverageSim(small_cc(), n_envs=2), CoverageSim(small_cc(position_noise=5.0), n_envs=2)
    for sim in (clean, noisy):
        sim.reset([5, 6])
    np.testing.assert_array_equal(noisy.density, clean.density)  # the world is drawn before any estimate
    for _ in range(5):
        for sim in (clean, noisy):
            _steps(sim, 1)
        np.testing.assert_array_equal(noisy.positions, clean.positions)
        np.testing.assert_array_equal(noisy.reward, clean.reward)
        np.testing.assert_array_equal(noisy.moments.cost, clean.moments.cost)
        np.testing.assert_array_equal(noisy.explored_counts, clean.explored_counts)
        np.testing.assert_array_equal(noisy.explored, clean.explored)
        for a, b in zip(noisy.union_map_moments(), clean.union_map_moments()):
            np.testing.assert_array_equal(a, b)
        assert not np.array_equal(noisy.features(), clean.features())
        assert not np.array_equal(noisy.estimates, noisy.positions)


def test_observations_are_those_at_the_estimates():
    """Without explored maps every observation depends on the positions only: the noisy sim's are
    those of a clean sim placed at its estimates."""
    config = CoverageConfig(n_robots=8, comm_radius=6.0, position_noise=0.5)
    noisy, clean = CoverageSim(config), CoverageSim(config.replace(position_noise=0.0))
    noisy.reset([9])
    _steps(noisy, 3)
    clean.reset([9], positions=noisy.estimates)
    np.testing.assert_array_equal(noisy.features(), clean.features())
    np.testing.assert_array_equal(noisy.observed.adjacency, clean.moments.adjacency)
    np.testing.assert_array_equal(noisy.area_offsets(), clean.area_offsets())
    for a, b in zip(noisy.graph(0), clean.graph(0)):
        np.testing.assert_array_equal(a, b)
    truth = CoverageSim(config.replace(position_noise=0.0))
    truth.reset([9], positions=noisy.positions)
    np.testing.assert_array_equal(noisy.moments.cost, truth.moments.cost)
    assert not np.array_equal(noisy.features(), truth.features())
    assert not np.array_equal(noisy.graph(0)[1], truth.graph(0)[1])


def test_env_infos_and_dict_observations_use_the_estimates():
    env = coverage_env.parallel_env(obs_mode="dict", n_robots=6, position_noise=0.5)
    observations, infos = env.reset(seed=2)
    estimates, adjacency = env.sim.estimates[0], env.sim.observed.adjacency[0]
    assert not np.array_equal(estimates, env.positions)
    for i, agent in enumerate(env.possible_agents):
        neighbours = np.flatnonzero(adjacency[i])
        np.testing.assert_allclose(infos[agent]["displacements"], estimates[neighbours] - estimates[i])
        mask = observations[agent]["neighbour_mask"].astype(bool)
        offsets = observations[agent]["neighbours"][mask]
        assert len(offsets) == min(len(neighbours), env.config.max_neighbours)
        distances = np.linalg.norm(estimates[neighbours] - estimates[i], axis=-1)
        np.testing.assert_allclose(np.linalg.norm(offsets, axis=-1), np.sort(distances)[: len(offsets)], rtol=1e-6)


def test_map_neighbour_channels_placed_by_the_estimates():
    noisy = CoverageSim(small_cc(position_noise=5.0))
    noisy.reset([4])
    clean = CoverageSim(small_cc())
    clean.reset([4], positions=noisy.estimates)
    # channels 1-3 (neighbours, boundary) depend on the positions only; 0 and 4 on the explored set
    np.testing.assert_array_equal(noisy.map_observations()[:, :, 1:4], clean.map_observations()[:, :, 1:4])
    truth = CoverageSim(small_cc())
    truth.reset([4])
    assert not np.array_equal(noisy.map_observations()[:, :, 1:3], truth.map_observations()[:, :, 1:3])


def test_noise_reproducible_per_seed_and_batch():
    config = small_cc(position_noise=5.0)
    record = ("reward", "positions", "estimates", "features")
    together = rollout(DecentralizedCVT(), config, [3, 4, 5], record=record, batch_size=3)
    apart = rollout(DecentralizedCVT(), config, [3, 4, 5], record=record, batch_size=1)
    for key in record:
        np.testing.assert_array_equal(together[key], apart[key])
    other = rollout(DecentralizedCVT(), config, [6], record=record)
    assert not np.array_equal(other["estimates"][0] - other["positions"][0],
                              together["estimates"][0] - together["positions"][0])


def test_decentralized_baselines_see_noise_references_do_not():
    clean, noisy = small_cc(), small_cc(position_noise=5.0)
    seeds = [3, 4]
    for policy, sees in ((DecentralizedCVT(), True), (CentralizedCVT(), False), (ClairvoyantCVT(), False)):
        a = rollout(policy, clean, seeds, record=("reward", "positions"))
        b = rollout(policy, noisy, seeds, record=("reward", "positions"))
        assert np.array_equal(a["positions"], b["positions"]) != sees, type(policy).__name__
    paper = CoverageConfig(max_cycles=10)
    a = rollout(LloydPolicy(), paper, seeds, record=("positions",))
    b = rollout(LloydPolicy(), paper.replace(position_noise=0.3), seeds, record=("positions",))
    assert not np.array_equal(a["positions"], b["positions"])


def test_resetting_some_environments_redraws_only_theirs():
    sim = CoverageSim(CoverageConfig(n_robots=6, position_noise=0.5), n_envs=3)
    sim.reset([1, 2, 3])
    _steps(sim, 2)
    estimates, features = sim.estimates.copy(), sim.features()
    sim.reset([7], env_indices=[1])
    np.testing.assert_array_equal(sim.estimates[[0, 2]], estimates[[0, 2]])
    np.testing.assert_array_equal(sim.features()[[0, 2]], features[[0, 2]])
    alone = CoverageSim(CoverageConfig(n_robots=6, position_noise=0.5))
    alone.reset([7])
    np.testing.assert_array_equal(sim.estimates[1], alone.estimates[0])
    np.testing.assert_array_equal(sim.features()[1], alone.features()[0])
    np.testing.assert_array_equal(sim.observed.adjacency[1], alone.observed.adjacency[0])
