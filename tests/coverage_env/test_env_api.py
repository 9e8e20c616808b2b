"""The public API of the coverage env: constructor, spaces, reset / step contracts, the graph, the
state, the oracle and rewards."""
from __future__ import annotations

import math
import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium
import numpy as np
import pytest

import coverage_env
from coverage_env.centralized import CoverageGymEnv
from coverage_env.domain import l_shaped_room
from tests.envs import inside_polygon, random_actions, snapshot


# ------------------------------------------------------------------------- public API
def test_constructor_keywords_and_spaces():
    env = coverage_env.parallel_env(
        width=6, length=12, resolution=0.25, n_robots=7, sensing_radius=1.5, max_speed=0.5, max_cycles=9, n_peaks=3
    )
    assert env.sim.domain.shape == (24, 48) and env.sim.domain.bounds == (0.0, 0.0, 6.0, 12.0)
    assert env.possible_agents == [f"robot_{i}" for i in range(7)]
    assert env.action_space("robot_0") == gymnasium.spaces.Box(-0.5, 0.5, (2,), np.float32)
    assert env.observation_space("robot_6").shape == (3,)
    obs, infos = env.reset(seed=0)
    assert env.unwrapped.positions.shape == (7, 2) and env.positions.dtype == np.float64
    assert env.oracle().mixture.means.shape == (3, 2)
    assert set(obs) == set(infos) == set(env.possible_agents)
    with pytest.raises(ValueError, match="robot_7"):
        env.observation_space("robot_7")
    steps = 0
    while env.agents:
        env.step({a: np.array([1.0, 1.0]) for a in env.agents})
        steps += 1
        assert np.all(np.linalg.norm(np.diff(np.stack(list(env.trails)[-2:]), axis=0), axis=-1) <= 0.5 + 1e-12)
    assert steps == 9


def test_reset_with_positions():
    env = coverage_env.parallel_env(n_robots=3)
    given = np.array([[0.0, 0.0], [8.0, 40.0], [4.0, 20.0]])  # boundary points are inside
    obs, _ = env.reset(seed=1, options={"positions": given})
    np.testing.assert_array_equal(env.positions, given)
    env.positions[0] = 5.0  # a copy
    np.testing.assert_array_equal(env.positions, given)
    # the same positions on another seed: another density, same start
    env.reset(seed=2, options={"positions": given.tolist()})
    np.testing.assert_array_equal(env.positions, given)
    # the gym env passes options through
    genv = CoverageGymEnv(n_robots=3)
    genv.reset(seed=1, options={"positions": given})
    np.testing.assert_array_equal(genv.positions, given)


@pytest.mark.parametrize(
    "positions, message",
    [
        (np.zeros((2, 2)), "shape"),
        (np.zeros((3, 3)), "shape"),
        (np.zeros(6), "shape"),
        (np.array([[1.0, 1.0], [np.nan, 1.0], [2.0, 2.0]]), "NaN"),
        (np.array([[1.0, 1.0], [np.inf, 1.0], [2.0, 2.0]]), "inf"),
        (np.array([[1.0, 1.0], [2.0, 2.0], [8.5, 2.0]]), "robot_2.*outside"),
        (np.array([[-1e-9, 1.0], [2.0, 2.0], [3.0, 3.0]]), "robot_0.*outside"),
        (np.array([[1.0, 1.0], [2.0, 40.01], [3.0, 3.0]]), "robot_1.*outside"),
        ("abc", "convert|numeric|positions"),
    ],
)
def test_reset_rejects_bad_positions(positions, message):
    env = coverage_env.parallel_env(n_robots=3)
    env.reset(seed=0)
    env.step({a: np.array([0.3, 0.2]) for a in env.agents})
    before = snapshot(env)
    with pytest.raises(ValueError, match=message):
        env.reset(seed=5, options={"positions": positions})
    assert snapshot(env) == before


def test_reset_rejects_positions_in_the_notch_of_the_l_room():
    env = coverage_env.parallel_env(domain=l_shaped_room(), width=20, length=20, n_robots=2)
    env.reset(seed=0, options={"positions": [[5.0, 15.0], [15.0, 5.0]]})
    with pytest.raises(ValueError, match="robot_1.*outside"):
        env.reset(seed=0, options={"positions": [[5.0, 15.0], [15.0, 15.0]]})


def test_reset_accepts_positions_on_the_boundary_of_the_l_room():
    """Robots on the boundary are part of the contract: every vertex and edge point of the L-room."""
    on_boundary = np.array(
        [[0, 0], [20, 0], [20, 10], [10, 10], [10, 20], [0, 20], [15, 10], [10, 15], [5, 20], [20, 5], [0, 7], [3, 0]],
        dtype=float,
    )
    assert np.all(inside_polygon(l_shaped_room(), on_boundary))
    env = coverage_env.parallel_env(domain=l_shaped_room(), width=20, length=20, n_robots=len(on_boundary))
    assert np.all(env.sim.domain.contains(on_boundary)), on_boundary[~env.sim.domain.contains(on_boundary)]
    env.reset(seed=0, options={"positions": on_boundary})
    np.testing.assert_array_equal(env.positions, on_boundary)
    obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    # just outside the inner walls is still outside
    assert not env.sim.domain.contains(np.array([[15.0, 10.001], [10.001, 15.0], [10.001, 10.001]])).any()


@pytest.mark.parametrize("n_robots", [1, 2, 10])
def test_graph(n_robots):
    env = coverage_env.parallel_env(n_robots=n_robots)
    rng = np.random.default_rng(n_robots)
    env.reset(seed=0)
    area = 8 * 40
    for _ in range(5):
        edges, weights = env.graph()
        assert edges.shape[0] == 2 and edges.dtype == np.int64 and weights.shape == (edges.shape[1],)
        pairs = set(map(tuple, edges.T.tolist()))
        assert len(pairs) == edges.shape[1]
        assert pairs == {(j, i) for i, j in pairs}, "graph must be symmetric"
        assert all(i != j for i, j in pairs)
        p = env.positions
        expected = math.sqrt(n_robots / area) * np.linalg.norm(p[edges[0]] - p[edges[1]], axis=-1)
        np.testing.assert_allclose(weights, expected, rtol=1e-12)
        if n_robots == 1:
            assert edges.shape == (2, 0)
        elif n_robots == 2:
            assert pairs == {(0, 1), (1, 0)}
        else:  # Voronoi graph of points in general position is connected
            assert len({i for i, _ in pairs}) == n_robots
        # the infos list the same neighbours
        obs, _, _, _, infos = env.step(random_actions(env, rng))
        edges, _ = env.graph()
        for i, agent in enumerate(env.possible_agents):
            assert infos[agent]["neighbours"] == [f"robot_{j}" for j in edges[1][edges[0] == i]]


def test_graph_edge_scale_override_and_coincident_robots():
    env = coverage_env.parallel_env(n_robots=3, edge_scale=2.0)
    env.reset(seed=0, options={"positions": [[1.0, 1.0], [1.0, 1.0], [5.0, 30.0]]})
    edges, weights = env.graph()
    p = env.positions
    np.testing.assert_allclose(weights, 2.0 * np.linalg.norm(p[edges[0]] - p[edges[1]], axis=-1))
    pairs = set(map(tuple, edges.T.tolist()))
    assert pairs == {(j, i) for i, j in pairs}
    assert (0, 1) in pairs  # coincident robots are joined
    obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    for agent in env.agents:
        assert env.observation_space(agent).contains(obs[agent])


def test_state():
    env = coverage_env.parallel_env(n_robots=6)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    while env.agents:
        state = env.state()
        assert state.dtype == np.float32 and state.shape == env.state_space.shape == (30,)
        assert env.state_space.contains(state)
        np.testing.assert_array_equal(state[:12], env.positions.ravel().astype(np.float32))
        env.step(random_actions(env, rng, scale=5.0))


def test_oracle():
    env = coverage_env.parallel_env(n_peaks=4)
    rng = np.random.default_rng(3)
    for seed in range(3):
        env.reset(seed=seed)
        oracle = env.oracle()
        h = oracle.domain.resolution
        assert oracle.density.shape == (80, 400)
        assert math.isclose(oracle.density.sum() * h * h, 1.0, rel_tol=1e-12)
        assert np.all(oracle.density >= 0)
        mixture = oracle.mixture
        assert mixture.means.shape == (4, 2) and mixture.sigmas.shape == (4,)
        assert np.all(oracle.domain.contains(mixture.means))
        assert np.all((mixture.sigmas >= 0.7) & (mixture.sigmas <= 1.0))
        np.testing.assert_allclose(mixture.weights, 0.25)
        # read-only, and detached from the simulator: the privileged door cannot alter the episode
        for array in (oracle.density, oracle.tables):
            with pytest.raises(ValueError):
                array[0, 0] = 1.0
        assert not np.shares_memory(oracle.tables, env.sim.tables)
        assert not np.shares_memory(oracle.density, env.sim.density)
        for _ in range(4):
            _, rewards, *_ = env.step(random_actions(env, rng))
            assert oracle.coverage_reward(env.positions) == rewards["robot_0"] == env.coverage_reward
    # the oracle also evaluates other configurations, batched
    batch = np.stack([env.positions, env.positions[::-1]])
    values = oracle.coverage_reward(batch)
    assert values.shape == (2,) and np.allclose(values, env.coverage_reward)


def test_reward_is_coverage_quality_brute_force():
    """J(p) = -Σ_i ∫_{V_i} ||p_i - q||² φ dq, checked against per-pixel labelling."""
    env = coverage_env.parallel_env(n_robots=6, resolution=0.2)
    env.reset(seed=7)
    _, rewards, *_ = env.step({a: np.zeros(2) for a in env.agents})
    oracle = env.oracle()
    q = oracle.domain.pixel_centres().reshape(-1, 1, 2)
    d2 = ((q - env.positions[None]) ** 2).sum(-1).min(-1)
    brute = -(oracle.density.ravel() * d2).sum() * oracle.domain.resolution**2
    assert math.isclose(rewards["robot_0"], brute, rel_tol=2e-2)
    assert len(set(rewards.values())) == 1


@pytest.mark.parametrize("obs_mode", ["paper", "dict"])
def test_rewards_identical_and_equal_j(obs_mode):
    env = coverage_env.parallel_env(obs_mode=obs_mode)
    env.reset(seed=9)
    rng = np.random.default_rng(9)
    while env.agents:
        _, rewards, terms, truncs, _ = env.step(random_actions(env, rng))
        values = set(rewards.values())
        assert len(values) == 1 and set(rewards) == set(env.possible_agents)
        (value,) = values
        assert isinstance(value, float) and value <= 0.0
        assert value == env.coverage_reward == env.sim.reward[0]
        assert not any(terms.values())


def test_delta_reward_sums_to_total_improvement():
    env = coverage_env.parallel_env(reward_mode="delta")
    twin = coverage_env.parallel_env(reward_mode="coverage")
    env.reset(seed=3)
    twin.reset(seed=3)
    j0 = env.coverage_reward
    assert j0 == twin.coverage_reward
    rng = np.random.default_rng(5)
    total, previous = 0.0, j0
    while env.agents:
        actions = random_actions(env, rng)
        _, rewards, *_ = env.step(actions)
        _, coverage, *_ = twin.step(actions)
        assert math.isclose(rewards["robot_0"], coverage["robot_0"] - previous, rel_tol=1e-12, abs_tol=1e-12)
        previous = coverage["robot_0"]
        total += rewards["robot_0"]
    assert math.isclose(total, env.coverage_reward - j0, rel_tol=1e-9, abs_tol=1e-9)


def test_delta_reward_in_gym_env():
    env = CoverageGymEnv(reward_mode="delta", max_cycles=10)
    _, info = env.reset(seed=0)
    j0, total = info["coverage_reward"], 0.0
    for _ in range(10):
        _, reward, _, _, info = env.step(env.action_space.sample())
        total += reward
    assert math.isclose(total, info["coverage_reward"] - j0, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.parametrize(
    "fields",
    [
        {},
        {"obs_mode": "dict"},
        {"obs_mode": "dict", "n_robots": 2, "max_neighbours": 3},
        {"n_robots": 1},
        {"sensing_radius": 0.0},
        {"sensing_radius": math.inf, "n_robots": 20},
        {"domain": l_shaped_room(), "width": 20, "length": 20, "obs_mode": "dict"},
    ],
    ids=["paper", "dict", "dict-2", "N=1", "r=0", "r=inf", "L-room"],
)
def test_observations_in_spaces_for_random_episodes(fields):
    env = coverage_env.parallel_env(**fields, max_cycles=32)
    rng = np.random.default_rng(0)
    for seed in range(2):
        obs, infos = env.reset(seed=seed)
        while True:
            assert set(obs) == set(env.possible_agents)
            for agent, value in obs.items():
                assert env.observation_space(agent).contains(value), (agent, value)
                info = infos[agent]
                assert set(info) >= {"neighbours", "displacements", "mass", "centroid"}
                assert info["displacements"].shape == (len(info["neighbours"]), 2)
                assert 0.0 <= info["mass"] <= 1.0 + 1e-12
            assert env.state_space.contains(env.state())
            if fields.get("obs_mode") == "dict":
                for agent, value in obs.items():
                    degree = len(infos[agent]["neighbours"])
                    count = min(degree, env.config.max_neighbours)
                    assert value["neighbour_mask"].tolist() == [1] * count + [0] * (env.config.max_neighbours - count)
                    # the nearest Voronoi neighbours first, zero padded
                    norms = np.sort(np.linalg.norm(infos[agent]["displacements"], axis=-1))[:count]
                    np.testing.assert_allclose(np.linalg.norm(value["neighbours"][:count], axis=-1), norms, rtol=1e-6)
                    assert not value["neighbours"][count:].any()
            if fields.get("sensing_radius") == math.inf:
                assert math.isclose(sum(i["mass"] for i in infos.values()), 1.0, rel_tol=1e-9)
            if not env.agents:
                break
            obs, _, _, _, infos = env.step(random_actions(env, rng, scale=3.0))


def test_truncation_at_max_cycles():
    for T in (1, 5):
        env = coverage_env.parallel_env(max_cycles=T)
        env.reset(seed=0)
        for t in range(T):
            assert env.agents == env.possible_agents
            _, rewards, terms, truncs, infos = env.step({a: np.zeros(2) for a in env.agents})
            assert set(truncs) == set(terms) == set(rewards) == set(env.possible_agents)
            assert all(truncs.values()) == (t == T - 1) and any(truncs.values()) == (t == T - 1)
            assert not any(terms.values())
        assert env.agents == []
        with pytest.raises(RuntimeError, match="reset"):
            env.step({})
        env.reset(seed=1)
        assert env.agents == env.possible_agents
    genv = CoverageGymEnv(max_cycles=3)
    genv.reset(seed=0)
    assert [genv.step(genv.action_space.sample())[3] for _ in range(3)] == [False, False, True]
    with pytest.raises(RuntimeError, match="reset"):
        genv.step(genv.action_space.sample())


def test_infos_list_the_graph_neighbours_and_their_displacements():
    env = coverage_env.parallel_env(max_cycles=6)
    rng = np.random.default_rng(1)
    _, infos = env.reset(seed=4)
    while True:
        (sources, targets), _ = env.graph()
        positions = env.positions
        for i, agent in enumerate(env.possible_agents):
            neighbours = targets[sources == i]
            assert infos[agent]["neighbours"] == [env.possible_agents[j] for j in sorted(neighbours)]
            assert np.array_equal(infos[agent]["displacements"], positions[np.sort(neighbours)] - positions[i])
        if not env.agents:
            break
        _, _, _, _, infos = env.step(random_actions(env, rng, scale=3.0))
