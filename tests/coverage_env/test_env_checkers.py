"""The upstream checkers (PettingZoo, Gymnasium, SB3) and the registration of the coverage env."""
from __future__ import annotations

import os
import subprocess
import sys
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import gymnasium
import pettingzoo
import pytest

from coverage_env import coverage_v0
from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv
from coverage_env.domain import l_shaped_room
from coverage_env.env import CoverageEnv
from tests.envs import ENV_ID

# ------------------------------------------------------------------ upstream checkers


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
