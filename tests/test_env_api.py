"""The public API of the coverage environments: upstream checkers (PettingZoo, Gymnasium, SB3),
registration, reset / step contracts, rewards, the oracle, bad input and domain confinement."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium
import numpy as np
import pettingzoo
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

import coverage_env
from coverage_env import coverage_v0
from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv
from coverage_env.domain import l_shaped_room
from coverage_env.env import CoverageEnv

ENV_ID = "coverage_env/Coverage-v0"


def random_actions(env, rng, scale=1.0):
    return {agent: (scale * rng.uniform(-1, 1, 2)).astype(np.float32) for agent in env.agents}


def snapshot(env: CoverageEnv):
    """Everything a step may change, as bytes (bit-identity)."""
    sim = env.sim
    return (
        sim.positions.tobytes(),
        sim.steps.tobytes(),
        sim.reward.tobytes(),
        sim.previous_reward.tobytes(),
        sim.features().tobytes(),
        tuple(env.agents),
        len(env.trails),
    )


# ------------------------------------------------------------------ upstream checkers
@pytest.fixture
def quiet():
    """Silence the checkers' advisory warnings (e.g. Dict observations are 'not a Box')."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def test_parallel_api_test(quiet):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(coverage_v0.parallel_env(), num_cycles=1000)


@pytest.mark.parametrize("obs_mode", ["paper", "dict"])
def test_aec_api_test(quiet, obs_mode):
    from pettingzoo.test import api_test

    api_test(coverage_v0.env(obs_mode=obs_mode), num_cycles=1000)


@pytest.mark.parametrize(
    "fields",
    [{"obs_mode": "dict", "n_robots": 3}, {"domain": l_shaped_room(), "width": 20, "length": 20}, {"n_robots": 1}],
    ids=["dict", "l_room", "N=1"],
)
def test_parallel_api_test_variants(quiet, fields):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(coverage_v0.parallel_env(**fields), num_cycles=200)


def test_seed_tests():
    from pettingzoo.test import parallel_seed_test, seed_test

    parallel_seed_test(coverage_v0.parallel_env)
    seed_test(coverage_v0.env)


def test_max_cycles_test():
    from pettingzoo.test import max_cycles_test

    max_cycles_test(coverage_v0)


def test_state_test(quiet):
    # pettingzoo 1.27: state_test(env, parallel_env, num_cycles): AEC state() + parallel state()
    from pettingzoo.test import state_test

    state_test(coverage_v0.env(), coverage_v0.parallel_env(), num_cycles=100)


def _without_checker_warnings(check, *modules):
    """Run a checker that reports problems as warnings; fail on any warning raised from `modules`."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check()
    found = [f"{w.filename}: {w.message}" for w in caught if any(m in w.filename for m in modules)]
    assert not found, found


_GYM_CHECKERS = ("gymnasium/utils/env_checker", "gymnasium/utils/passive_env_checker", "gymnasium/logger")


def test_gymnasium_check_env_without_render():
    from gymnasium.utils.env_checker import check_env

    _without_checker_warnings(lambda: check_env(gymnasium.make(ENV_ID).unwrapped, skip_render_check=True), *_GYM_CHECKERS)


def test_gymnasium_check_env_full():
    pytest.importorskip("coverage_env.rendering")
    pytest.importorskip("pygame")
    from gymnasium.utils.env_checker import check_env

    _without_checker_warnings(lambda: check_env(gymnasium.make(ENV_ID).unwrapped), *_GYM_CHECKERS)


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    _without_checker_warnings(
        lambda: check_env(gymnasium.make(ENV_ID).unwrapped, warn=True), "stable_baselines3", *_GYM_CHECKERS
    )


# ------------------------------------------------------------------------ registration
def test_pettingzoo_registration():
    par = pettingzoo.make("parallel", ENV_ID, n_robots=3)
    assert isinstance(par, CoverageEnv) and par.possible_agents == ["robot_0", "robot_1", "robot_2"]
    aec = pettingzoo.make("aec", ENV_ID, n_robots=3)
    assert isinstance(aec, pettingzoo.AECEnv) and isinstance(aec.unwrapped, CoverageEnv)
    aec.reset(seed=0)
    assert aec.unwrapped.positions.shape == (3, 2)
    # pettingzoo.make forwards max_cycles
    assert pettingzoo.make("parallel", ENV_ID, max_cycles=7).config.max_cycles == 7


def test_gymnasium_registration():
    env = gymnasium.make(ENV_ID, n_robots=4)
    assert isinstance(env.unwrapped, CoverageGymEnv)
    assert env.observation_space.shape == (12,) and env.action_space.shape == (8,)
    vec = gymnasium.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert type(vec) is CoverageVectorEnv and vec.num_envs == 4
    assert type(gymnasium.make_vec(ENV_ID, num_envs=2)) is CoverageVectorEnv
    obs, info = vec.reset(seed=0)
    assert obs.shape == (4, 30) and vec.observation_space.contains(obs)


def test_gymnasium_module_prefix_in_fresh_process():
    code = (
        "import sys, gymnasium\n"
        "assert 'coverage_env' not in sys.modules\n"
        "env = gymnasium.make('coverage_env:coverage_env/Coverage-v0', n_robots=3)\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "assert obs.shape == (9,) and r < 0\n"
        "print('OK', type(env.unwrapped).__name__)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "OK CoverageGymEnv" in result.stdout


# ------------------------------------------------------------------------- vector env
def test_vector_env_matches_single_envs():
    seed, b, n, steps = 11, 4, 5, 20
    vec = gymnasium.make_vec(ENV_ID, num_envs=b, vectorization_mode="vector_entry_point", n_robots=n, max_cycles=steps)
    gyms = [CoverageGymEnv(n_robots=n, max_cycles=steps) for _ in range(b)]
    pars = [coverage_env.parallel_env(n_robots=n, max_cycles=steps) for _ in range(b)]
    obs, info = vec.reset(seed=seed)
    for k in range(b):
        g_obs, g_info = gyms[k].reset(seed=seed + k)
        p_obs, _ = pars[k].reset(seed=seed + k)
        np.testing.assert_array_equal(obs[k], g_obs)
        np.testing.assert_array_equal(obs[k], np.concatenate([p_obs[a] for a in pars[k].possible_agents]))
        assert info["coverage_reward"][k] == g_info["coverage_reward"]
        np.testing.assert_array_equal(vec.sim.density[k], gyms[k].oracle().density)
    rng = np.random.default_rng(0)
    for t in range(steps):
        actions = rng.uniform(-1.5, 1.5, (b, 2 * n)).astype(np.float32)
        obs, rewards, terms, truncs, info = vec.step(actions)
        for k in range(b):
            g = gyms[k].step(actions[k])
            p_obs, p_rew, _, p_trunc, _ = pars[k].step(dict(zip(pars[k].agents, actions[k].reshape(n, 2))))
            np.testing.assert_array_equal(obs[k], g[0])
            assert rewards[k] == g[1] == p_rew["robot_0"]
            assert terms[k] == g[2] is False
            assert truncs[k] == g[3] == p_trunc["robot_0"] == (t == steps - 1)
            np.testing.assert_array_equal(vec.sim.positions[k], gyms[k].positions)
            np.testing.assert_array_equal(vec.sim.positions[k], pars[k].positions)


def test_vector_env_autoreset_next_step():
    b, n, T = 3, 4, 5
    vec = CoverageVectorEnv(num_envs=b, n_robots=n, max_cycles=T)
    vec.reset(seed=[5, 6, 7])
    first_density = vec.sim.density.copy()
    rng = np.random.default_rng(1)
    for episode in range(3):
        for t in range(T):
            obs, rewards, terms, truncs, _ = vec.step(rng.uniform(-1, 1, (b, 2 * n)))
            assert not terms.any()
            assert np.all(truncs == (t == T - 1)), (episode, t, truncs)
            assert np.all(vec.sim.steps == t + 1)
            assert np.all(rewards < 0)
        frozen = vec.sim.positions.copy()
        # the next step resets every finished environment: first observation, reward 0, not done;
        # its action is ignored
        obs, rewards, terms, truncs, info = vec.step(np.full((b, 2 * n), 0.9))
        assert np.all(rewards == 0.0) and not terms.any() and not truncs.any()
        assert np.all(vec.sim.steps == 0)
        assert not np.array_equal(vec.sim.positions, frozen)
        np.testing.assert_array_equal(obs, vec.sim.features().reshape(b, -1))
        np.testing.assert_array_equal(info["coverage_reward"], vec.sim.reward)
        assert vec.observation_space.contains(obs)
        assert not np.array_equal(vec.sim.density, first_density)  # new episodes, new densities
        first_density = vec.sim.density.copy()


def test_vector_env_autoreset_is_seeded():
    def run():
        vec = CoverageVectorEnv(num_envs=2, n_robots=3, max_cycles=4)
        vec.reset(seed=3)
        rng = np.random.default_rng(2)
        out = []
        for _ in range(14):
            obs, rew, *_ = vec.step(rng.uniform(-1, 1, (2, 6)))
            out.append(obs.tobytes() + rew.tobytes())
        return out

    assert run() == run()


def test_vector_env_partial_reset_positions_and_bad_actions():
    vec = CoverageVectorEnv(num_envs=2, n_robots=3)
    start = np.array([[[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]], [[4.0, 4.0], [5.0, 5.0], [6.0, 6.0]]])
    vec.reset(seed=0, options={"positions": start})
    np.testing.assert_array_equal(vec.sim.positions, start)
    bad = np.zeros((2, 6))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"robot_1.*environment 1.*finite"):
        vec.step(bad)
    np.testing.assert_array_equal(vec.sim.positions, start)
    with pytest.raises(ValueError, match="6 numbers"):
        vec.step(np.zeros((2, 5)))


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
    assert np.all(_inside_polygon(l_shaped_room(), on_boundary))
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


def _inside_polygon(polygon: np.ndarray, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Points inside `polygon` or within `tol` of its boundary."""
    inside = Path(polygon).contains_points(points)
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0.0, 1.0)
    gap = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(-1)
    return inside | (gap <= tol)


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
                assert np.all(_inside_polygon(l_shaped_room(), p)), p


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
        assert np.all(_inside_polygon(l_shaped_room(), p))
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
    from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv

    with pytest.raises(ValueError, match="obs_mode"):
        CoverageGymEnv(obs_mode="dict")
    with pytest.raises(ValueError, match="obs_mode"):
        CoverageVectorEnv(num_envs=2, obs_mode="dict")
