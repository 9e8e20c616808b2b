"""`benchmarks.swarm.swarm_config`: the paper world scaled to other team sizes at constant density."""

from __future__ import annotations

import pytest

from benchmarks.swarm import swarm_config
from coverage_env.config import CoverageConfig
from coverage_env.domain import Domain


@pytest.mark.parametrize("n_robots", [10, 40, 80, 640, 1000, 2560, 333])
def test_scaled_worlds_keep_the_densities_and_fit_whole_pixels(n_robots):
    base = CoverageConfig()
    config = swarm_config(n_robots)
    area, base_area = config.width * config.length, base.width * base.length
    assert config.n_robots == n_robots
    assert n_robots / area == pytest.approx(base.n_robots / base_area, rel=0.01)
    assert config.n_peaks / area == pytest.approx(base.n_peaks / base_area, rel=0.01)
    assert config.init_spread**2 / area == pytest.approx(base.init_spread**2 / base_area, rel=0.01)
    assert config.sensing_radius == base.sensing_radius and config.sigma_range == base.sigma_range
    Domain.from_config(config)  # whole pixels


def test_the_scaled_world_of_the_paper_config_is_the_paper_config_at_its_own_size():
    assert swarm_config(10) == CoverageConfig()
    config = swarm_config(1000, CoverageConfig(sensing_radius=3.0))
    assert (config.width, config.length, config.n_peaks, config.sensing_radius) == (80.0, 400.0, 500, 3.0)
