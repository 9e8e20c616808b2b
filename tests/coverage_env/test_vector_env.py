"""The native Gymnasium vector env: equal to single envs, the three autoreset modes, seeding, partial resets."""
from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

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


# ------------------------------------------------------------------------- autoreset modes
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_autoreset_mode_is_declared_as_gymnasium_declares_it(mode):
    for given in (mode, mode.value):
        vec = gymnasium.make_vec(ENV_ID, num_envs=2, autoreset_mode=given)
        assert type(vec) is CoverageVectorEnv
        assert vec.autoreset_mode is mode and vec.metadata["autoreset_mode"] is mode
    assert gymnasium.make_vec(ENV_ID, num_envs=2).autoreset_mode is AutoresetMode.NEXT_STEP
    assert CoverageVectorEnv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # the class keeps its default


def test_bad_autoreset_mode_and_render_mode_are_refused():
    modes = r"\['NextStep', 'SameStep', 'Disabled'\]"
    with pytest.raises(ValueError, match=rf"autoreset_mode='Sometimes': must be one of {modes}"):
        CoverageVectorEnv(num_envs=2, autoreset_mode="Sometimes")
    with pytest.raises(ValueError, match=r"render_mode='rgb_array': CoverageVectorEnv does not render"):
        gymnasium.make_vec(ENV_ID, num_envs=2, render_mode="rgb_array")


def test_same_step_autoreset_is_next_step_one_step_earlier():
    """SAME_STEP returns at an episode's last step what NEXT_STEP returns one step later (the
    same new episodes: both draw their seeds from one generator), and the final observation and
    info of the finished episode in infos, with Gymnasium's masks."""
    b, n, T = 3, 4, 5
    same = CoverageVectorEnv(num_envs=b, n_robots=n, max_cycles=T, autoreset_mode="SameStep")
    nxt = CoverageVectorEnv(num_envs=b, n_robots=n, max_cycles=T)
    np.testing.assert_array_equal(same.reset(seed=9)[0], nxt.reset(seed=9)[0])
    rng = np.random.default_rng(3)
    for episode in range(2):
        for t in range(T):
            actions = rng.uniform(-1, 1, (b, 2 * n))
            s_obs, s_rew, s_term, s_trunc, s_info = same.step(actions)
            n_obs, n_rew, n_term, n_trunc, n_info = nxt.step(actions)
            np.testing.assert_array_equal(s_rew, n_rew)
            assert not s_term.any() and np.all(s_trunc == n_trunc) and np.all(s_trunc == (t == T - 1))
            if t < T - 1:
                np.testing.assert_array_equal(s_obs, n_obs)
                assert "final_obs" not in s_info
        assert s_info["_final_obs"].all() and s_info["_final_info"].all()
        np.testing.assert_array_equal(np.stack(s_info["final_obs"]), n_obs)
        np.testing.assert_array_equal(s_info["final_info"]["coverage_reward"], n_info["coverage_reward"])
        assert s_info["final_info"]["_coverage_reward"].all()
        np.testing.assert_array_equal(same.sim.steps, 0)
        reset_obs, reward, *_ , reset_info = nxt.step(rng.uniform(-1, 1, (b, 2 * n)))  # NEXT_STEP's reset step
        np.testing.assert_array_equal(s_obs, reset_obs)
        np.testing.assert_array_equal(s_info["coverage_reward"], reset_info["coverage_reward"])
        assert same.observation_space.contains(s_obs)


def test_same_step_final_obs_only_for_the_finished_environments():
    vec = CoverageVectorEnv(num_envs=3, n_robots=3, max_cycles=2, autoreset_mode="SameStep")
    vec.reset(seed=0)
    vec.step(np.zeros((3, 6)))
    vec.reset(seed=[None, 7, None], options={"reset_mask": np.array([False, True, False])})
    _, _, _, truncated, info = vec.step(np.zeros((3, 6)))
    assert truncated.tolist() == [True, False, True]
    assert [o is None for o in info["final_obs"]] == [False, True, False]
    assert info["_final_obs"].tolist() == [True, False, True]
    assert info["final_info"]["_peaks_covered"].tolist() == [True, False, True]
    np.testing.assert_array_equal(vec.sim.steps, [0, 1, 0])


def test_disabled_autoreset_and_reset_mask():
    b, n, T = 3, 3, 2
    vec = CoverageVectorEnv(num_envs=b, n_robots=n, max_cycles=T, autoreset_mode=AutoresetMode.DISABLED)
    vec.reset(seed=0)
    for _ in range(T):
        *_, truncated, _ = vec.step(np.zeros((b, 2 * n)))
    assert truncated.all()
    state = (vec.sim.positions.tobytes(), vec.sim.steps.tobytes())
    with pytest.raises(RuntimeError, match=r"environment\(s\) \[0, 1, 2\] finished their episode.*reset_mask"):
        vec.step(np.zeros((b, 2 * n)))
    for bad, match in [([True, False, True], "numpy bool array of shape \\(3,\\), got list"),
                       (np.array([1, 0, 1]), "got ndarray int64 \\(3,\\)"), (np.ones(2, dtype=bool), "\\(2,\\)"),
                       (np.zeros(3, dtype=bool), "resets no environment")]:
        with pytest.raises(ValueError, match=match):
            vec.reset(options={"reset_mask": bad})
    with pytest.raises(ValueError, match="seed 1.5"):
        vec.reset(seed=[1, 1.5, 2], options={"reset_mask": np.array([True, False, False])})
    assert (vec.sim.positions.tobytes(), vec.sim.steps.tobytes()) == state
    # only the masked environment restarts, on the seed of its position in the list
    kept = vec.sim.positions[[0, 2]].copy()
    obs, info = vec.reset(seed=[100, 42, 200], options={"reset_mask": np.array([False, True, False])})
    single = CoverageGymEnv(n_robots=n, max_cycles=T)
    np.testing.assert_array_equal(obs[1], single.reset(seed=42)[0])
    np.testing.assert_array_equal(vec.sim.positions[[0, 2]], kept)
    np.testing.assert_array_equal(vec.sim.steps, [T, 0, T])
    with pytest.raises(RuntimeError, match=r"\[0, 2\] finished"):
        vec.step(np.zeros((b, 2 * n)))
    vec.reset(options={"reset_mask": np.array([True, False, True]), "positions": np.full((2, n, 2), 3.0)})
    np.testing.assert_array_equal(vec.sim.positions[[0, 2]], 3.0)
    vec.step(np.zeros((b, 2 * n)))
    np.testing.assert_array_equal(vec.sim.steps, [1, 1, 1])


def test_infos_carry_gymnasium_masks_and_its_info_wrappers_work():
    from gymnasium.wrappers.vector import DictInfoToList, RecordEpisodeStatistics

    _, info = CoverageVectorEnv(num_envs=2).reset(seed=0)
    assert set(info) == {"coverage_reward", "_coverage_reward", "peaks_covered", "_peaks_covered"}
    assert info["_coverage_reward"].dtype == bool and info["_peaks_covered"].all()
    vec = DictInfoToList(RecordEpisodeStatistics(CoverageVectorEnv(num_envs=2, n_robots=3, max_cycles=3)))
    _, infos = vec.reset(seed=0)
    assert isinstance(infos, list) and set(infos[0]) == {"coverage_reward", "peaks_covered"}
    for _ in range(3):
        _, _, _, truncated, infos = vec.step(np.zeros((2, 6)))
    assert truncated.all() and infos[1]["episode"]["l"] == 3
    assert infos[0]["coverage_reward"] == vec.unwrapped.sim.reward[0]
