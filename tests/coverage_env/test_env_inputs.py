"""Bad input to the coverage env and confinement of the robots to the domain."""
from __future__ import annotations

import math
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import coverage_env
from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv
from coverage_env.domain import l_shaped_room
from tests.envs import inside_polygon, snapshot


# --------------------------------------------------------------------------- bad input
def _bad_cases():
    ok = np.array([0.1, 0.2], dtype=np.float32)
    cases = {
        "nan": ("robot_3", np.array([np.nan, 0.0]), r"robot_3.*(finite|nan)"),
        "inf": ("robot_3", np.array([0.0, np.inf]), r"robot_3.*(finite|inf)"),
        "-inf list": ("robot_0", [-np.inf, 1.0], r"robot_0.*(finite|inf)"),
        "shape 3": ("robot_3", np.zeros(3), r"robot_3.*shape"),
        "shape 1x2": ("robot_3", np.zeros((1, 2)), r"robot_3.*shape"),
        "scalar": ("robot_3", 0.5, r"robot_3.*shape"),
        "string": ("robot_3", "left", r"robot_3.*numeric"),
        "numeric strings": ("robot_3", ["0.1", "0.2"], r"robot_3.*numeric"),
        "None": ("robot_3", None, r"robot_3.*numeric"),
        "object": ("robot_3", object(), r"robot_3.*numeric"),
        "complex": ("robot_3", np.array([1j, 0.0]), r"robot_3.*numeric"),
        "ragged": ("robot_3", [0.1, [0.2]], r"robot_3.*(numeric|shape)"),
    }
    out = []
    for name, (agent, action, pattern) in cases.items():
        out.append(pytest.param(lambda agents, a=agent, x=action: {**dict.fromkeys(agents, ok), a: x}, pattern, id=name))
    out.append(
        pytest.param(lambda agents: {k: ok for k in agents if k != "robot_4"}, r"missing.*robot_4", id="missing")
    )
    out.append(pytest.param(lambda agents: {**dict.fromkeys(agents, ok), "robot_99": ok}, r"unknown.*robot_99", id="unknown"))
    out.append(
        pytest.param(
            lambda agents: {**{k: ok for k in agents if k != "robot_4"}, "robot_99": ok}, r"robot_99|robot_4", id="swap"
        )
    )
    out.append(pytest.param(lambda agents: [ok] * len(agents), r"dict", id="not a dict"))
    return out


@pytest.mark.parametrize("make_actions, pattern", _bad_cases())
def test_bad_actions_raise_and_leave_state_unchanged(make_actions, pattern):
    env = coverage_env.parallel_env(n_robots=5)
    twin = coverage_env.parallel_env(n_robots=5)
    env.reset(seed=2)
    twin.reset(seed=2)
    move = {a: np.array([0.4, -0.3]) for a in env.agents}
    env.step(move)
    twin.step(move)
    before = snapshot(env)
    with pytest.raises(ValueError, match=pattern):
        env.step(make_actions(list(env.agents)))
    assert snapshot(env) == before
    # and the episode continues bit-identically to one that never saw the bad action
    a = env.step(move)
    b = twin.step(move)
    assert snapshot(env) == snapshot(twin)
    assert a[1] == b[1]
    for agent in env.agents:
        assert a[0][agent].tobytes() == b[0][agent].tobytes()


def test_bad_action_in_gym_env():
    env = CoverageGymEnv(n_robots=3)
    env.reset(seed=0)
    before = snapshot(env._env)
    action = np.zeros(6, dtype=np.float32)
    action[5] = np.nan
    with pytest.raises(ValueError, match=r"robot_2.*finite"):
        env.step(action)
    with pytest.raises(ValueError, match="6 numbers"):
        env.step(np.zeros(4))
    assert snapshot(env._env) == before


@pytest.mark.parametrize("max_speed", [0.3, 1.0, 2.5])
def test_long_actions_are_clipped_in_norm(max_speed):
    env = coverage_env.parallel_env(n_robots=3, max_speed=max_speed, width=40, length=40)
    start = np.array([[20.0, 20.0], [10.0, 30.0], [30.0, 10.0]])
    env.reset(seed=0, options={"positions": start})
    actions = {
        "robot_0": np.array([30.0, 40.0]),  # long: scaled down along (0.6, 0.8)
        "robot_1": np.array([max_speed, max_speed], dtype=np.float32),  # a corner of the action box
        "robot_2": np.array([0.1 * max_speed, -0.2 * max_speed]),  # short: moves exactly by it
    }
    env.step(actions)
    moved = env.positions - start
    np.testing.assert_allclose(moved[0], max_speed * np.array([0.6, 0.8]), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(moved[:2], axis=-1), max_speed, rtol=1e-6)
    np.testing.assert_allclose(moved[1], max_speed / math.sqrt(2), rtol=1e-6)
    np.testing.assert_allclose(moved[2], [0.1 * max_speed, -0.2 * max_speed], rtol=1e-12)
    np.testing.assert_allclose(env.positions[1] - start[1], moved[1])


def test_robots_stop_at_walls():
    env = coverage_env.parallel_env(n_robots=2)
    env.reset(seed=0, options={"positions": [[7.7, 20.0], [0.2, 0.3]]})
    env.step({"robot_0": np.array([5.0, 0.0]), "robot_1": np.array([-1.0, -1.0])})
    np.testing.assert_allclose(env.positions, [[8.0, 20.0], [0.0, 0.0]], atol=1e-12)
    # L-room: a robot in the upper arm runs into the inner wall x = 10 and stays left of it
    room = coverage_env.parallel_env(domain=l_shaped_room(), width=20, length=20, n_robots=2)
    room.reset(seed=0, options={"positions": [[9.5, 15.0], [15.0, 9.5]]})
    for _ in range(3):
        room.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([0.0, 1.0])})
    p = room.positions
    assert 9.9 <= p[0, 0] <= 10.0 and p[0, 1] == 15.0
    assert 9.9 <= p[1, 1] <= 10.0 and p[1, 0] == 15.0


@pytest.mark.parametrize("room", [False, True], ids=["rectangle", "l_room"])
def test_robots_never_leave_the_domain(room):
    fields = {"domain": l_shaped_room(), "width": 20, "length": 20} if room else {"width": 3, "length": 5}
    env = coverage_env.parallel_env(**fields, n_robots=8, max_speed=2.0, max_cycles=100, init_spread=1.0)
    domain = env.sim.domain
    rng = np.random.default_rng(17)
    for seed in range(3):
        env.reset(seed=seed)
        while env.agents:
            # mostly huge actions, sometimes tiny ones, sometimes a steady push into one direction
            kind = rng.integers(3)
            if kind == 0:
                actions = {a: rng.normal(0, 50, 2) for a in env.agents}
            elif kind == 1:
                actions = {a: rng.normal(0, 0.05, 2) for a in env.agents}
            else:
                direction = rng.normal(0, 1, 2)
                actions = dict.fromkeys(env.agents, 10 * direction)
            before = env.positions
            env.step(actions)
            p = env.positions
            assert np.all(np.isfinite(p))
            assert np.all(domain.contains(p)), p[~domain.contains(p)]
            assert np.all(np.linalg.norm(p - before, axis=-1) <= 2.0 + 1e-9)
            x0, y0, x1, y1 = domain.bounds
            assert np.all((p >= (x0, y0)) & (p <= (x1, y1)))
            if room:
                assert np.all(inside_polygon(l_shaped_room(), p)), p


def test_reset_warns_on_unknown_options():
    env = coverage_env.parallel_env(n_robots=2)
    with pytest.warns(UserWarning, match="unknown option"):
        env.reset(seed=0, options={"posiitons": [[1, 1], [2, 2]]})


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.01, 1.0, 100.0, 1e6]),
    max_speed=st.sampled_from([0.25, 1.0, 3.0]),
    room=st.booleans(),
)
def test_motion_property(seed, scale, max_speed, room):
    """From any inside start, any finite action: the robot moves at most max_speed, stays inside,
    and on the rectangle ends exactly at clip(p + u scaled to max_speed)."""
    fields = {"domain": l_shaped_room(), "width": 20, "length": 20} if room else {"width": 4, "length": 6}
    env = _property_env(max_speed, room, fields)
    rng = np.random.default_rng(seed)
    start = env.sim.domain.sample(rng, env.config.n_robots)
    if rng.random() < 0.3:  # some robots exactly on a vertex of the outline
        start[: len(env.sim.domain.outline) // 2] = env.sim.domain.outline[: len(env.sim.domain.outline) // 2]
    env.reset(seed=0, options={"positions": start})
    u = scale * rng.normal(size=(env.config.n_robots, 2))
    env.step(dict(zip(env.agents, u)))
    p = env.positions
    assert np.all(np.linalg.norm(p - start, axis=-1) <= max_speed * (1 + 1e-12))
    assert np.all(env.sim.domain.contains(p))
    if room:
        assert np.all(inside_polygon(l_shaped_room(), p))
    else:
        norm = np.linalg.norm(u, axis=-1, keepdims=True)
        expected = np.clip(start + u * np.minimum(1.0, max_speed / norm), 0.0, (4.0, 6.0))
        np.testing.assert_allclose(p, expected, rtol=0, atol=1e-12)


_PROPERTY_ENVS: dict = {}


def _property_env(max_speed, room, fields):
    key = (max_speed, room)
    if key not in _PROPERTY_ENVS:
        _PROPERTY_ENVS[key] = coverage_env.parallel_env(**fields, n_robots=6, max_speed=max_speed)
    return _PROPERTY_ENVS[key]


def test_joint_views_refuse_dict_observations_instead_of_ignoring_them():
    from coverage_env.centralized import CoverageGymEnv

    with pytest.raises(ValueError, match="obs_mode"):
        CoverageGymEnv(obs_mode="dict")
    with pytest.raises(ValueError, match="obs_mode"):
        CoverageVectorEnv(num_envs=2, obs_mode="dict")
