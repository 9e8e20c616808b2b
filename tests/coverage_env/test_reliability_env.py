"""Bad input to the environments never scores: each case is refused with a message naming what is
wrong, or handled by a documented rule, and a fuzz test over the batched paths."""

from __future__ import annotations

import math
import pickle

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import coverage_env
from benchmarks.evaluate import evaluate
from coverage_env import CoverageConfig, CoverageSim
from coverage_env.centralized import CoverageVectorEnv
from coverage_env.domain import MAX_PIXELS, Domain
from coverage_env.env import TRAIL_LENGTH


def _state(sim: CoverageSim) -> tuple[bytes, ...]:
    return sim.positions.tobytes(), sim.steps.tobytes(), sim.reward.tobytes(), sim.previous_reward.tobytes()


# ------------------------------------------------------------------ non-finite actions
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_batched_step_refuses_non_finite_actions_naming_env_and_robot(bad):
    sim = CoverageSim(CoverageConfig(), n_envs=2)
    sim.reset(seeds=[0, 1])
    before = _state(sim)
    actions = np.zeros((2, 10, 2))
    actions[1, 3, 0] = bad
    with pytest.raises(ValueError, match="robot_3 in environment 1 is not finite"):
        sim.step(actions)
    assert _state(sim) == before


def test_batched_step_refuses_actions_of_the_wrong_shape():
    sim = CoverageSim(CoverageConfig(), n_envs=2)
    sim.reset(seeds=[0, 1])
    with pytest.raises(ValueError, match=r"shape \(2, 10, 2\)"):
        sim.step(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="numbers"):
        sim.step([["a"] * 2] * 10)


def test_vector_env_refuses_non_finite_actions_even_for_an_environment_being_reset():
    vec = CoverageVectorEnv(num_envs=3, max_cycles=1)
    vec.reset(seed=0)
    vec.step(np.zeros((3, 20)))  # every environment is truncated: the next step resets them all
    actions = np.zeros((3, 20))
    actions[2, 5] = np.nan
    with pytest.raises(ValueError, match="robot_2 in environment 2"):
        vec.step(actions)


def test_evaluation_of_a_policy_that_outputs_nan_is_an_error_not_a_score():
    class NaNPolicy:
        def reset_batch(self, sim):
            pass

        def act_batch(self, sim):
            return np.full(sim.positions.shape, np.nan)

    with pytest.raises(ValueError, match="not finite"):
        evaluate(NaNPolicy(), CoverageConfig(max_cycles=3), seeds=[0, 1])


def test_a_non_finite_coverage_is_an_error(monkeypatch):
    sim = CoverageSim(CoverageConfig(), n_envs=2)
    sim.reset(seeds=[0, 1])
    import coverage_env.sim as sim_module

    real = sim_module.cell_moments

    def broken(*args, **kwargs):
        moments = real(*args, **kwargs)
        moments.cost[-1, 0] = np.nan
        return moments

    monkeypatch.setattr(sim_module, "cell_moments", broken)
    with pytest.raises(FloatingPointError, match=r"environment\(s\) \[1\]"):
        sim.step(np.zeros((2, 10, 2)))


def test_huge_finite_actions_move_a_full_step_in_their_direction():
    sim = CoverageSim(CoverageConfig(), n_envs=1)
    sim.reset(positions=np.full((1, 10, 2), [4.0, 20.0]))
    actions = np.zeros((1, 10, 2))
    actions[0, 0] = [1.7e308, 1.7e308]
    actions[0, 1] = [-1.7e308, 0.0]
    sim.step(actions)
    np.testing.assert_allclose(sim.positions[0, 0], [4.0 + math.sqrt(0.5), 20.0 + math.sqrt(0.5)])
    np.testing.assert_allclose(sim.positions[0, 1], [3.0, 20.0])


# ------------------------------------------------------------------ stepping before reset
def test_stepping_before_reset_raises():
    with pytest.raises(RuntimeError, match="before reset"):
        CoverageSim(CoverageConfig(), n_envs=2).step(np.zeros((2, 10, 2)))
    vec = gymnasium.make_vec("coverage_env/Coverage-v0", num_envs=2)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((2, 20), dtype=np.float32))


# ------------------------------------------------------------------ densities
@pytest.mark.parametrize("value", [1e308, 1e-320, 5e-324])
def test_extreme_density_values_give_the_uniform_density(value):
    uniform = CoverageSim(density=np.ones((80, 400)))
    extreme = CoverageSim(density=np.full((80, 400), value))
    for sim in (uniform, extreme):
        sim.reset(seeds=[0])
    np.testing.assert_allclose(extreme.density, uniform.density, rtol=1e-12)
    assert extreme.reward[0] == pytest.approx(uniform.reward[0], rel=1e-12) and extreme.reward[0] < -1


# ------------------------------------------------------------------ domains
@pytest.mark.parametrize(
    "fields, match",
    [
        ({"resolution": 100}, "resolution 100 does not divide the domain width"),
        ({"resolution": 0.3}, "resolution 0.3 does not divide the domain width"),
        ({"width": 0.01}, "does not divide the domain width 0.01"),
        ({"length": 40.05}, "does not divide the domain length 40.05"),
    ],
)
def test_a_resolution_that_does_not_divide_the_rectangle_is_refused(fields, match):
    with pytest.raises(ValueError, match=match) as error:
        CoverageConfig(**fields)
    assert "CoverageConfig.resolution" in str(error.value)


def test_the_rectangle_raster_is_exactly_the_domain():
    for width, length, resolution in ((8, 40, 0.1), (8, 40, 0.5), (3, 7, 1), (1024, 1024, 1.0), (0.3, 0.6, 0.1)):
        domain = Domain.rectangle(width, length, resolution)
        np.testing.assert_allclose(domain.bounds, (0, 0, width, length), rtol=1e-12)


def _star(points: int, step: int, radius: float = 10.0) -> np.ndarray:
    angles = 2 * np.pi * step * np.arange(points) / points
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


@pytest.mark.parametrize(
    "polygon",
    [
        _star(5, 2),  # pentagram
        [[0, 0], [2, 2], [2, 0], [0, 2]],  # symmetric figure-8 (bow tie)
        [[0, 0], [4, 0], [4, 4], [2, 0], [0, 4]],  # a vertex touching an edge
        [[0, 0], [6, 0], [4, 0], [4, 4], [0, 4]],  # an edge folding back onto the previous one
    ],
)
def test_self_intersecting_polygons_are_refused_by_name(polygon):
    with pytest.raises(ValueError, match="intersects itself: edge"):
        CoverageConfig(domain=np.asarray(polygon, dtype=float))


def test_simple_polygons_still_pass_and_a_closing_vertex_is_dropped():
    square = [[0, 0], [4, 0], [4, 4], [0, 4]]
    closed = Domain.polygon(square + [[0, 0]], 0.1)
    assert len(closed.outline) == 4
    np.testing.assert_array_equal(closed.mask, Domain.polygon(square, 0.1).mask)
    assert Domain.polygon(coverage_env.domain.l_shaped_room(), 0.1).mask.sum() == 30000
    assert Domain.polygon(_star(7, 1), 0.5).mask.any()  # a convex heptagon


def test_collinear_vertices_still_say_zero_area():
    with pytest.raises(ValueError, match="zero area"):
        CoverageConfig(domain=np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))


def test_oversized_rasters_are_refused_with_their_size():
    with pytest.raises(ValueError, match=r"1e\+14 pixels .* exceeds MAX_PIXELS"):
        CoverageConfig(domain=np.array([[0.0, 0.0], [1e6, 0.0], [1e6, 1e6]]))
    with pytest.raises(ValueError, match="exceeds MAX_PIXELS"):
        CoverageConfig(width=5000, length=5000, resolution=1.0)
    assert MAX_PIXELS >= 4096 * 4096  # the large-world transfer case, 2048^2, fits


# ------------------------------------------------------------------ starts, trails, spaces
@pytest.mark.parametrize("n_robots", [200, 500])
def test_large_teams_start_inside_the_domain_on_every_seed(n_robots):
    env = coverage_env.parallel_env(n_robots=n_robots)
    for seed in range(5):
        env.reset(seed=seed)
        assert env.sim.domain.contains(env.positions).all()
        centre = env.positions.mean(axis=0)
        assert np.linalg.norm(env.positions - centre, axis=-1).max() <= 2 * env.config.init_spread


def test_trails_are_bounded_by_the_trail_length():
    env = coverage_env.parallel_env(max_cycles=3 * TRAIL_LENGTH)
    env.reset(seed=0)
    while env.agents:
        env.step({agent: np.array([0.1, 0.1]) for agent in env.agents})
    assert len(env.trails) == TRAIL_LENGTH
    np.testing.assert_array_equal(env.trails[-1], env.positions)


def test_vector_env_position_error_names_the_batch_shape():
    vec = CoverageVectorEnv(num_envs=3)
    with pytest.raises(ValueError, match=r"3 environment\(s\) must have shape \(3, 10, 2\), got \(10, 2\)"):
        vec.reset(seed=0, options={"positions": np.full((10, 2), 1.0)})


def test_dict_observations_need_a_neighbour_slot():
    with pytest.raises(ValueError, match='max_neighbours=0: must be >= 1 with obs_mode="dict"'):
        coverage_env.parallel_env(obs_mode="dict", max_neighbours=0)
    coverage_env.parallel_env(max_neighbours=0)  # unused by "paper" observations


# ------------------------------------------------------------------ fuzz
FLOATS = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True, width=64)
SPECIAL = st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e-310, 1.0, -1.0, 1e308, -1e308, 1.7976931348623157e308,
                           np.nan, np.inf, -np.inf])
VALUES = st.one_of(FLOATS, SPECIAL)


def _check_outcome(step, sim: CoverageSim) -> None:
    """A step either raises ValueError (and leaves the state alone) or keeps every invariant."""
    before = _state(sim)
    try:
        step()
    except ValueError as error:
        assert "not finite" in str(error)
        assert _state(sim) == before
        return
    assert np.isfinite(sim.reward).all() and (sim.reward <= 0).all()
    assert sim.domain.contains(sim.positions).all()
    assert np.isfinite(sim.features()).all()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actions=arrays(np.float64, (2, 4, 2), elements=VALUES))
def test_fuzz_batched_step(actions):
    sim = CoverageSim(CoverageConfig(n_robots=4, n_peaks=2), n_envs=2)
    sim.reset(seeds=[0, 1])
    _check_outcome(lambda: sim.step(actions), sim)
    _check_outcome(lambda: sim.step(np.nan_to_num(actions, nan=0.0, posinf=1e308, neginf=-1e308)), sim)


_L_ROOM = CoverageConfig(domain=coverage_env.domain.l_shaped_room(4.0, 2.0), resolution=0.1, n_robots=4, n_peaks=2)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actions=arrays(np.float64, (3, 8), elements=VALUES), dtype=st.sampled_from([np.float32, np.float64]))
def test_fuzz_vector_env_on_a_non_convex_room(actions, dtype):
    vec = CoverageVectorEnv(num_envs=3, config=_L_ROOM)
    vec.reset(seed=0)
    with np.errstate(over="ignore"):
        cast = actions.astype(dtype)
    _check_outcome(lambda: vec.step(cast), vec.sim)


# ------------------------------------------------------------------ refused resets change nothing
#: CoverageControl's task in miniature, with explored maps (the state a half reset corrupted).
_MEMORY = CoverageConfig.coveragecontrol(width=128.0, length=128.0, n_robots=4, n_peaks=4, sigma_range=(6.0, 9.0),
                                         sensor_size=16.0, comm_radius=40.0, local_map_size=48.0, max_speed=3.0)


def _everything(sim: CoverageSim) -> bytes:
    """Every attribute of `sim` (arrays, generators' states, moments, explored runs), as bytes."""
    return pickle.dumps(vars(sim))


def _stepped_memory_sim() -> CoverageSim:
    sim = CoverageSim(_MEMORY, n_envs=2)
    sim.reset(seeds=[3, 4])
    sim.step(np.full((2, 4, 2), 1.5))
    return sim


@pytest.mark.parametrize("kwargs, match", [
    ({"seeds": [1, -1]}, r"seed -1 \(position 1\) must be an integer >= 0"),
    ({"seeds": [1, 1.5]}, r"seed 1.5 \(position 1\) must be an integer >= 0"),
    ({"seeds": [2.0, 1]}, r"seed 2.0 \(position 0\)"),
    ({"seeds": [1, True]}, r"seed True \(position 1\)"),
    ({"seeds": ["1", 2]}, r"seed '1' \(position 0\)"),
    ({"seeds": 7}, "seeds must be a sequence"),
    ({"seeds": [1, 2, 3]}, "got 3 seeds for 2 environments"),
    ({"seeds": [1], "env_indices": [2]}, r"env_indices \[2\] outside \[0, 2\)"),
    ({"seeds": [1, 2], "env_indices": [1, 1]}, "name an environment twice"),
    ({"seeds": [1], "env_indices": [0.5]}, "env_indices must be a sequence of integers"),
    ({"seeds": [1, 2], "positions": np.full((2, 4, 2), -5.0)}, "outside the domain"),
], ids=["negative", "fraction", "float", "bool", "str", "not-a-sequence", "count", "index-range", "index-twice",
        "index-float", "positions"])
def test_a_refused_reset_leaves_the_sim_exactly_as_it_was(kwargs, match):
    sim, twin = _stepped_memory_sim(), _stepped_memory_sim()
    before = _everything(sim)
    assert before == _everything(twin)
    with pytest.raises(ValueError, match=match):
        sim.reset(**kwargs)
    assert _everything(sim) == before
    # and it goes on exactly as the sim that was never asked: same explored maps, same rewards
    actions = np.full((2, 4, 2), -2.0)
    np.testing.assert_array_equal(sim.step(actions), twin.step(actions))
    assert _everything(sim) == _everything(twin)
    sim.reset(seeds=[5], env_indices=[1])
    twin.reset(seeds=[5], env_indices=[1])
    assert _everything(sim) == _everything(twin)


def test_numpy_integer_seeds_are_the_same_episodes_as_ints():
    a, b = CoverageSim(CoverageConfig(), n_envs=2), CoverageSim(CoverageConfig(), n_envs=2)
    a.reset(seeds=[3, 2**63 - 1])
    b.reset(seeds=np.array([3, 2**63 - 1], dtype=np.uint64))
    assert _everything(a) == _everything(b)


# ------------------------------------------------------------------ actions must be real numbers
@pytest.mark.parametrize("dtype, name", [(np.complex128, "complex128"), (np.bool_, "bool"), (np.str_, "<U")])
def test_non_real_actions_are_refused_by_the_sim_and_the_vector_env(dtype, name):
    sim = CoverageSim(CoverageConfig(), n_envs=2)
    sim.reset(seeds=[0, 1])
    before = _everything(sim)
    actions = np.ones((2, 10, 2)).astype(dtype)
    with pytest.raises(ValueError, match=f"actions must be real numbers .* got ndarray of {name}"):
        sim.step(actions)
    assert _everything(sim) == before
    vec = CoverageVectorEnv(num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=f"real numbers .* of {name}"):
        vec.step(actions.reshape(2, 20))
    sim.step(np.ones((2, 10, 2), dtype=np.int64))  # integers are numbers


def _torchrl_env(**kwargs):
    pytest.importorskip("torchrl")
    from coverage_env.torchrl_env import CoverageTorchRLEnv

    return CoverageTorchRLEnv(CoverageConfig(max_cycles=6), **kwargs)


@pytest.mark.parametrize("dtype", ["complex64", "bool"])
def test_the_torchrl_env_refuses_non_real_actions(dtype):
    import torch

    env = _torchrl_env(num_envs=2)
    td = env.reset()
    before = _everything(env.sim)
    td[env.group, "action"] = torch.ones(2, 10, 2, dtype=getattr(torch, dtype))
    with pytest.raises(ValueError, match=f"actions must be real numbers .* of {dtype}"):
        env.step(td)
    assert _everything(env.sim) == before


@pytest.mark.parametrize("seeds, match", [([1.5, 2, 3], r"seed 1.5 \(position 0\)"), ([1, 2, -3], r"seed -3"),
                                          ([1, 2], "got 2 seeds for 3 environments")])
def test_the_torchrl_env_refuses_bad_seeds_before_changing_anything(seeds, match):
    env, twin = _torchrl_env(num_envs=3), _torchrl_env(num_envs=3)
    for each in (env, twin):
        each.set_seed(10)
        each.reset()
        each.set_seed(20)  # the next reset's seeds, kept through a refused reset_with_seeds
    before = _everything(env.sim)
    with pytest.raises(ValueError, match=match):
        env.reset_with_seeds(seeds)
    assert _everything(env.sim) == before
    assert env.reset()["positions"].equal(twin.reset()["positions"])
    assert env.reset_with_seeds(np.array([4, 5, 6]))["positions"].equal(twin.reset_with_seeds([4, 5, 6])["positions"])


# ------------------------------------------------------------------ map observations need a range
def test_map_observations_with_an_unlimited_communication_range_are_refused():
    # channels 1-2 place and scale the neighbours by comm_radius: with inf they would be all zero
    with pytest.raises(ValueError, match=r'CoverageConfig.comm_radius=inf: must be finite with obs_mode="maps"'):
        _MEMORY.replace(obs_mode="maps", obs_map_size=8, comm_radius=math.inf)
    maps = _MEMORY.replace(obs_mode="maps", obs_map_size=8)
    assert maps.comm_radius == 40.0
    _MEMORY.replace(comm_radius=math.inf)  # explored maps alone need no range
