"""The native Gymnasium vector env: equal to single envs, autoreset, seeding, partial resets."""
from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium
import numpy as np
import pytest

import coverage_env
from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv
from tests.envs import ENV_ID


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
