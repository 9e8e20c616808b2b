"""`CoverageConfig`: validation (every invalid value is a `ValueError` naming field and value),
unknown keywords (a `TypeError`, as Python's), the JSON round trip and immutability."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import gymnasium
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import coverage_env
from coverage_env.config import CoverageConfig
from coverage_env.domain import Domain, l_shaped_room

# (field, invalid value, text the message must contain besides the field name)
INVALID = [
    ("n_robots", 0, "0"),
    ("n_robots", -3, "-3"),
    ("n_robots", 2.5, "2.5"),
    ("n_robots", True, "True"),
    ("sensing_radius", -1.0, "-1.0"),
    ("sensing_radius", -math.inf, "-inf"),
    ("sensing_radius", math.nan, "nan"),
    ("resolution", 0.0, "0.0"),
    ("resolution", -0.1, "-0.1"),
    ("width", 0.0, "0.0"),
    ("length", 0, "0"),
    ("width", -8.0, "-8.0"),
    ("max_speed", 0.0, "0.0"),
    ("max_speed", -1.0, "-1.0"),
    ("max_speed", math.inf, "inf"),
    ("sigma_range", (0, 1), "(0, 1)"),
    ("sigma_range", (-0.5, 1.0), "(-0.5, 1.0)"),
    ("sigma_range", (1.0, 0.5), "(1.0, 0.5)"),
    ("sigma_range", 0.7, "0.7"),
    ("max_cycles", 0, "0"),
    ("n_peaks", 0, "0"),
    ("init_spread", -1.0, "-1.0"),
    ("reward_mode", "sparse", "sparse"),
    ("obs_mode", "image", "image"),
    ("max_neighbours", -1, "-1"),
    ("edge_scale", 0.0, "0.0"),
    ("edge_scale", math.inf, "inf"),
]


def _ids(case):
    return f"{case[0]}={case[1]!r}"


@pytest.mark.parametrize("case", INVALID, ids=[_ids(c) for c in INVALID])
def test_invalid_value_names_field_and_value(case):
    field, value, shown = case
    with pytest.raises(ValueError) as error:
        CoverageConfig(**{field: value})
    message = str(error.value)
    assert field in message, message
    assert shown in message, message


@pytest.mark.parametrize("case", INVALID, ids=[_ids(c) for c in INVALID])
def test_invalid_value_through_parallel_env(case):
    field, value, shown = case
    with pytest.raises(ValueError) as error:
        coverage_env.parallel_env(**{field: value})
    assert field in str(error.value) and shown in str(error.value), str(error.value)


EMPTY_DOMAINS = {
    "two vertices": np.array([[0.0, 0.0], [5.0, 5.0]]),
    "one vertex": np.array([[1.0, 1.0]]),
    "not (V, 2)": np.array([0.0, 1.0, 2.0]),
    "no pixel": np.array([[0.0, 0.0], [0.04, 0.0], [0.0, 0.04]]),  # smaller than one 0.1 pixel
    "degenerate (collinear)": np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),
    "non-finite": np.array([[0.0, 0.0], [np.nan, 0.0], [0.0, 1.0]]),
}


@pytest.mark.parametrize("name", list(EMPTY_DOMAINS))
def test_empty_or_malformed_polygon_domain(name):
    polygon = EMPTY_DOMAINS[name]
    for build in (lambda: CoverageConfig(domain=polygon), lambda: coverage_env.parallel_env(domain=polygon)):
        with pytest.raises(ValueError, match=r"CoverageConfig\.domain") as error:
            build()
        assert "domain" in str(error.value)


def test_domain_object_with_other_resolution_is_rejected():
    domain = Domain.rectangle(4.0, 4.0, 0.2)
    with pytest.raises(ValueError, match="resolution"):
        CoverageConfig(domain=domain, resolution=0.1)


@pytest.mark.parametrize(
    "build",
    [
        lambda: coverage_env.parallel_env(foo=1),
        lambda: CoverageConfig.from_kwargs(foo=1),
        lambda: CoverageConfig().replace(foo=1),
        lambda: coverage_env.parallel_env(n_envs=2),  # a CoverageSim argument, not a config field
    ],
    ids=["parallel_env", "from_kwargs", "replace", "parallel_env(n_envs)"],
)
def test_unknown_keyword_is_rejected(build):
    # Python's wording, which callers such as TorchRL's GymEnv match on, and the known fields
    with pytest.raises(TypeError, match=r"unexpected keyword argument '(foo|n_envs)'; known fields: \[.*'n_robots'"):
        build()


def test_unknown_keyword_through_gymnasium_entry_points():
    from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv

    with pytest.raises(TypeError, match="unexpected keyword argument 'foo'"):
        CoverageGymEnv(foo=1)
    with pytest.raises(TypeError, match="unexpected keyword argument 'foo'"):
        CoverageVectorEnv(num_envs=2, foo=1)
    with pytest.raises(TypeError, match="unexpected keyword argument 'n_envs'"):
        CoverageVectorEnv(num_envs=2, n_envs=3)
    with pytest.raises(TypeError, match="unexpected keyword argument 'frameskip'"):
        gymnasium.make("coverage_env/Coverage-v0", frameskip=4)


def test_several_unknown_keywords_are_all_named():
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'bar' \(and \['foo'\]\)"):
        CoverageConfig.from_kwargs(foo=1, bar=2)


def test_stored_config_with_an_unknown_field_is_a_value_error():
    with pytest.raises(ValueError, match="unexpected keyword argument 'foo'"):
        CoverageConfig.from_json({**CoverageConfig().to_json(), "foo": 1})


def test_a_bad_value_stays_a_value_error():
    with pytest.raises(ValueError, match="CoverageConfig.n_robots"):
        CoverageConfig.from_kwargs(n_robots=0)


def test_valid_edge_cases_are_accepted():
    CoverageConfig(n_robots=1)
    CoverageConfig(sensing_radius=0.0)
    CoverageConfig(sensing_radius=math.inf)
    CoverageConfig(sigma_range=(0.5, 0.5))
    CoverageConfig(n_robots=np.int64(3), max_speed=np.float32(0.5))
    CoverageConfig(domain=l_shaped_room(), width=20, length=20)


def _roundtrip(config: CoverageConfig) -> CoverageConfig:
    text = json.dumps(config.to_json())  # must be plain JSON
    return CoverageConfig.from_json(json.loads(text))


@pytest.mark.parametrize(
    "fields",
    [
        {},
        {"sensing_radius": math.inf},
        {"sensing_radius": 0.0, "reward_mode": "delta", "obs_mode": "dict", "edge_scale": 0.25},
        {"domain": l_shaped_room(), "width": 20.0, "length": 20.0, "n_robots": 4},
        {"n_robots": np.int64(7), "max_cycles": np.int32(12), "max_speed": np.float32(0.5)},
        {"sigma_range": (0.2, 0.3), "n_peaks": 2, "init_spread": 0.0},
    ],
    ids=["default", "inf radius", "modes", "polygon", "numpy scalars", "peaks"],
)
def test_json_round_trip(fields):
    config = CoverageConfig(**fields)
    again = _roundtrip(config)
    assert again.to_json() == config.to_json()
    if config.domain is None:
        assert again == config
    if math.isinf(config.sensing_radius):
        assert again.sensing_radius == math.inf and isinstance(again.sensing_radius, float)


def test_json_round_trip_of_domain_object_and_density():
    domain = Domain.polygon(l_shaped_room(4.0, 2.0), 0.5)
    density = np.random.default_rng(0).random(domain.shape)
    config = CoverageConfig(domain=domain, resolution=0.5, density=density, n_robots=3)
    again = _roundtrip(config)
    assert isinstance(again.domain, Domain)
    assert np.array_equal(again.domain.mask, domain.mask)
    assert np.array_equal(again.density, density)
    assert again.to_json() == config.to_json()
    # the round-tripped config builds the same environment
    a, b = coverage_env.parallel_env(config=config), coverage_env.parallel_env(config=again)
    a.reset(seed=3)
    b.reset(seed=3)
    assert np.array_equal(a.positions, b.positions)
    assert a.coverage_reward == b.coverage_reward


@settings(max_examples=40, deadline=None)
@given(
    n_robots=st.integers(1, 50),
    sensing_radius=st.one_of(st.floats(0.0, 100.0), st.just(math.inf)),
    max_speed=st.floats(1e-3, 10.0),
    max_cycles=st.integers(1, 500),
    sigma=st.tuples(st.floats(0.01, 2.0), st.floats(0.0, 2.0)).map(lambda t: (t[0], t[0] + t[1])),
    reward_mode=st.sampled_from(["coverage", "delta"]),
    obs_mode=st.sampled_from(["paper", "dict"]),
)
def test_json_round_trip_property(n_robots, sensing_radius, max_speed, max_cycles, sigma, reward_mode, obs_mode):
    config = CoverageConfig(
        n_robots=n_robots,
        sensing_radius=sensing_radius,
        max_speed=max_speed,
        max_cycles=max_cycles,
        sigma_range=sigma,
        reward_mode=reward_mode,
        obs_mode=obs_mode,
    )
    assert _roundtrip(config) == config


def test_frozen():
    config = CoverageConfig()
    for field, value in [("n_robots", 3), ("sensing_radius", 1.0), ("domain", l_shaped_room())]:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(config, field, value)
    assert config.n_robots == 10 and config.sensing_radius == 2.0 and config.domain is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        del config.width


def test_replace_validates_and_keeps_the_original():
    config = CoverageConfig()
    smaller = config.replace(n_robots=3)
    assert smaller.n_robots == 3 and config.n_robots == 10
    with pytest.raises(ValueError, match=re.escape("n_robots=0")):
        config.replace(n_robots=0)


def test_env_exposes_its_config():
    env = coverage_env.parallel_env(n_robots=4, sensing_radius=math.inf, max_cycles=9)
    assert isinstance(env.config, CoverageConfig)
    assert (env.config.n_robots, env.config.sensing_radius, env.config.max_cycles) == (4, math.inf, 9)
    config = CoverageConfig(n_robots=3)
    assert coverage_env.parallel_env(config=config).config == config
    assert coverage_env.parallel_env(config=config, n_robots=5).config.n_robots == 5
