"""Determinism: a seed fixes the whole episode, bit for bit, within a process and across processes."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import coverage_env
from coverage_env.centralized import CoverageGymEnv, CoverageVectorEnv

STEPS = 64


def _action_sequence(n_robots: int, steps: int = STEPS, seed: int = 1234) -> np.ndarray:
    """A fixed pseudo-random (steps, N, 2) action sequence; some actions exceed max_speed."""
    return np.random.default_rng(seed).uniform(-1.6, 1.6, size=(steps, n_robots, 2)).astype(np.float32)


def parallel_trajectory(seed: int, steps: int = STEPS, **fields) -> list[bytes]:
    env = coverage_env.parallel_env(max_cycles=steps, **fields)
    actions = _action_sequence(env.config.n_robots, steps)
    obs, _ = env.reset(seed=seed)
    out = [env.positions.tobytes(), b"".join(_obs_bytes(obs[a]) for a in env.possible_agents), env.oracle().density.tobytes()]
    for t in range(steps):
        obs, rewards, terms, truncs, _ = env.step(dict(zip(env.agents, actions[t])))
        out.append(env.positions.tobytes())
        out.append(b"".join(_obs_bytes(obs[a]) for a in env.possible_agents))
        out.append(np.array([rewards[a] for a in env.possible_agents]).tobytes())
        out.append(bytes([any(terms.values()), all(truncs.values())]))
        out.append(env.state().tobytes())
    return out


def gym_trajectory(seed: int, steps: int = STEPS, **fields) -> list[bytes]:
    env = CoverageGymEnv(max_cycles=steps, **fields)
    actions = _action_sequence(env.config.n_robots, steps)
    obs, info = env.reset(seed=seed)
    out = [env.positions.tobytes(), obs.tobytes(), env.oracle().density.tobytes()]
    for t in range(steps):
        obs, reward, term, trunc, info = env.step(actions[t].ravel())
        out += [env.positions.tobytes(), obs.tobytes(), np.float64(reward).tobytes(), bytes([term, trunc])]
        out.append(np.float64(info["peaks_covered"]).tobytes())
    return out


def vector_trajectory(seed: int, steps: int = STEPS, num_envs: int = 3, **fields) -> list[bytes]:
    """Crosses an autoreset: 1.5 episodes of max_cycles = steps // 2 + 1."""
    env = CoverageVectorEnv(num_envs=num_envs, max_cycles=steps // 2 + 1, **fields)
    n = env.config.n_robots
    actions = np.random.default_rng(seed).uniform(-1.6, 1.6, size=(steps, num_envs, 2 * n))
    obs, _ = env.reset(seed=seed)
    out = [obs.tobytes()]
    for t in range(steps):
        obs, rewards, terms, truncs, _ = env.step(actions[t])
        out += [obs.tobytes(), rewards.tobytes(), truncs.tobytes(), env.sim.positions.tobytes()]
    return out


def _obs_bytes(obs) -> bytes:
    if isinstance(obs, dict):
        return b"".join(np.asarray(obs[k]).tobytes() for k in sorted(obs))
    return np.asarray(obs).tobytes()


def digest(chunks: list[bytes]) -> str:
    h = hashlib.sha256()
    for chunk in chunks:
        h.update(len(chunk).to_bytes(8, "little"))
        h.update(chunk)
    return h.hexdigest()


def all_digests() -> dict[str, str]:
    return {
        "parallel": digest(parallel_trajectory(7)),
        "parallel_dict_delta": digest(parallel_trajectory(7, obs_mode="dict", reward_mode="delta", n_robots=6)),
        "gym": digest(gym_trajectory(7)),
        "vector": digest(vector_trajectory(7, n_robots=4)),
    }


@pytest.mark.parametrize(
    "make",
    [
        lambda s: parallel_trajectory(s),
        lambda s: parallel_trajectory(s, obs_mode="dict", reward_mode="delta", sensing_radius=float("inf")),
        lambda s: gym_trajectory(s),
        lambda s: vector_trajectory(s),
    ],
    ids=["parallel", "parallel-dict-delta-inf", "gym", "vector-autoreset"],
)
def test_same_seed_same_trajectory(make):
    a, b = make(3), make(3)
    assert len(a) == len(b)
    for k, (x, y) in enumerate(zip(a, b)):
        assert x == y, f"trajectories differ at chunk {k}"
    assert a != make(4)


def test_reset_reuses_seed_exactly_on_one_env():
    env = coverage_env.parallel_env()
    actions = _action_sequence(10, 16)

    def run(seed):
        env.reset(seed=seed)
        out = [env.positions.tobytes()]
        for t in range(16):
            obs, rewards, *_ = env.step(dict(zip(env.agents, actions[t])))
            out.append(env.positions.tobytes() + np.float64(rewards["robot_0"]).tobytes())
        return out

    first = run(5)
    run(6)  # an episode in between must not leak into the next seeded one
    assert run(5) == first


def test_parallel_and_gym_envs_agree():
    """The joint env is the parallel env seen as one agent: same seed, same actions, same numbers."""
    par = parallel_trajectory(11, steps=16)
    gym_env = CoverageGymEnv(max_cycles=16)
    gym_env.reset(seed=11)
    env = coverage_env.parallel_env(max_cycles=16)
    env.reset(seed=11)
    assert par[0] == gym_env.positions.tobytes() == env.positions.tobytes()
    actions = _action_sequence(10, 16)
    for t in range(16):
        obs, reward, *_ = gym_env.step(actions[t].ravel())
        p_obs, p_rew, *_ = env.step(dict(zip(env.agents, actions[t])))
        assert obs.tobytes() == b"".join(p_obs[a].tobytes() for a in env.possible_agents)
        assert reward == p_rew["robot_0"]
        assert gym_env.positions.tobytes() == env.positions.tobytes() == par[3 + 5 * t]


def test_unseeded_resets_differ_and_seeded_gym_reset_chains():
    env = coverage_env.parallel_env()
    env.reset()
    a = env.oracle().density.copy()
    env.reset()
    assert not np.array_equal(a, env.oracle().density)
    # gymnasium convention: reset(seed=s) then reset() continues a seeded stream
    g1, g2 = CoverageGymEnv(), CoverageGymEnv()
    g1.reset(seed=8)
    g2.reset(seed=8)
    assert g1.reset()[0].tobytes() == g2.reset()[0].tobytes()
    assert np.array_equal(g1.oracle().density, g2.oracle().density)


def test_different_seeds_different_densities():
    env = coverage_env.parallel_env()
    densities, starts = [], []
    for seed in range(6):
        env.reset(seed=seed)
        densities.append(env.oracle().density.copy())
        starts.append(env.positions)
    for i in range(len(densities)):
        for j in range(i):
            assert not np.array_equal(densities[i], densities[j]), (i, j)
            assert not np.allclose(densities[i], densities[j], atol=1e-6), (i, j)
            assert not np.array_equal(starts[i], starts[j]), (i, j)


SCRIPT = textwrap.dedent(
    """
    import json, sys
    sys.path.insert(0, {tests!r})
    import test_determinism as t
    print("DIGESTS " + json.dumps(t.all_digests(), sort_keys=True))
    """
)


def _digests_in_subprocess(hash_seed: str) -> dict[str, str]:
    import json

    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "NUMBA_NUM_THREADS": "2"}
    code = SCRIPT.format(tests=os.path.dirname(os.path.abspath(__file__)))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr
    line = next(line for line in result.stdout.splitlines() if line.startswith("DIGESTS "))
    return json.loads(line[len("DIGESTS "):])


def test_same_trajectory_across_processes():
    first = _digests_in_subprocess("0")
    second = _digests_in_subprocess("12345")  # a different str-hash seed must not matter either
    assert first == second
    assert first == all_digests(), "this process and fresh processes disagree"
