"""p - g, the optional area-centroid input (`coverage_env.sim.area_offsets`), against the per-pixel
brute force of tests/reference.py on the uniform density, and through the sim and the env."""

from __future__ import annotations

import numpy as np
import pytest

from coverage_env import density
from coverage_env.config import CoverageConfig
from coverage_env.domain import Domain
from coverage_env.env import CoverageEnv
from coverage_env.sim import CoverageSim, area_offsets
from imitation.dataset import with_area_offsets
from tests.reference import pixel_moments


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("radius", [1.0, 2.0, np.inf])
def test_area_offsets_match_the_pixel_brute_force_on_the_uniform_density(seed, radius):
    domain = Domain.rectangle(8.0, 40.0, 0.1)
    rng = np.random.default_rng(seed)
    positions = domain.sample(rng, 10)
    uniform = density.normalize(np.ones(domain.shape), domain)
    _, centroid, _, _, _ = pixel_moments(positions, uniform, domain, radius)
    # The per-pixel labelling's own O(h) error, as in test_geometry's centroid check.
    np.testing.assert_allclose(area_offsets(positions, domain, radius), positions - centroid, atol=0.05)


def test_a_lone_robot_far_from_the_walls_has_no_offset_and_one_at_a_wall_points_towards_it():
    domain = Domain.rectangle(8.0, 40.0, 0.05)
    offsets = area_offsets(np.array([[[4.0, 20.0]], [[0.5, 20.0]]]), domain, 2.0)
    np.testing.assert_allclose(offsets[0, 0], 0.0, atol=1e-9)
    # Half the disk is cut away beyond x = 0, so the centroid lies towards +x: p - g points to -x.
    assert offsets[1, 0, 0] < -0.3 and abs(offsets[1, 0, 1]) < 1e-9


def test_an_edge_robot_of_a_cluster_points_back_into_the_cluster():
    domain = Domain.rectangle(8.0, 40.0, 0.05)
    row = np.array([[4.0, 19.0], [4.0, 20.0], [4.0, 21.0]])
    offsets = area_offsets(row, domain, 2.0)
    assert offsets[0, 1] > 0.3 and offsets[2, 1] < -0.3  # the free side is outward, g lies there
    np.testing.assert_allclose(offsets[1], 0.0, atol=1e-9)
    np.testing.assert_allclose(offsets[0], -offsets[2], atol=1e-9)


def test_area_offsets_keep_the_leading_shape_and_refuse_bad_positions():
    domain = Domain.rectangle(8.0, 40.0, 0.1)
    positions = domain.sample(np.random.default_rng(0), 2 * 3 * 5).reshape(2, 3, 5, 2)
    offsets = area_offsets(positions, domain, 2.0)
    assert offsets.shape == positions.shape and offsets.dtype == np.float32
    np.testing.assert_array_equal(offsets[1, 2], area_offsets(positions[1, 2], domain, 2.0))
    with pytest.raises(ValueError, match=r"\(\.\.\., N, 2\)"):
        area_offsets(np.zeros((4, 3)), domain, 2.0)


def test_sim_and_env_give_the_same_area_offsets():
    config = CoverageConfig()
    sim = CoverageSim(config, n_envs=3)
    sim.reset(seeds=[5, 6, 7])
    np.testing.assert_array_equal(sim.area_offsets(), area_offsets(sim.positions, sim.domain, config.sensing_radius))
    env = CoverageEnv(config=config)
    env.reset(seed=6)
    np.testing.assert_array_equal(env.area_offsets(), sim.area_offsets()[1])


@pytest.mark.parametrize("sensor", [{}, {"sensor": "square", "sensor_size": 6.0}], ids=["disk", "square"])
def test_training_data_and_the_deployed_policy_read_the_same_area_offsets(sensor):
    config = CoverageConfig(**sensor)
    sim = CoverageSim(config, n_envs=4)
    sim.reset(seeds=[11, 12, 13, 14])
    stored = sim.positions.astype(np.float32)[:, None]  # a dataset's (E, T, N, 2) float32 positions
    trained_on = with_area_offsets({"positions": stored}, config)["area_offsets"][:, 0]
    deployed = CoverageSim(config, n_envs=4)
    deployed.reset(positions=stored[:, 0])
    np.testing.assert_array_equal(trained_on, deployed.area_offsets())  # what GNNPolicy.act_batch reads
    env = CoverageEnv(config=config)
    env.reset(options={"positions": stored[2, 0]})
    np.testing.assert_array_equal(trained_on[2], env.area_offsets())  # what GNNPolicy.act reads
