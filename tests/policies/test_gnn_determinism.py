"""The shipped GNN's actions depend on the state only: not on the batch size, torch's thread count or
the path (PettingZoo loop or batched sim); and numba's kernels leave torch's thread count alone."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv
from coverage_env.sim import CoverageSim
from policies.gnn import CoverageGNN, GNNPolicy

SEEDS = list(range(10000, 10016))


@pytest.fixture(scope="module")
def policy() -> GNNPolicy:
    return GNNPolicy.pretrained("paper-k2")


@pytest.fixture
def torch_threads():
    """Restores torch's thread count after the test."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def states(policy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """64 states (features, adjacency, positions) of 16 paper-config episodes at t = 0, 5, 20 and 60."""
    sim = CoverageSim(CoverageConfig(), n_envs=len(SEEDS))
    sim.reset(seeds=SEEDS)
    policy.reset_batch(sim)
    kept = []
    for t in range(61):
        if t in (0, 5, 20, 60):
            kept.append((sim.features(), sim.moments.adjacency.copy(), sim.positions.copy()))
        sim.step(policy.act_batch(sim))
    return tuple(np.concatenate(arrays) for arrays in zip(*kept))


def test_actions_do_not_depend_on_batch_size_or_threads(policy, states, torch_threads):
    features, adjacency, positions = states
    results = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for batch in (1, 7, 64):
            chunks = range(0, len(features), batch)
            results[threads, batch] = np.concatenate(
                [policy.act_batch(features[i:i + batch], adjacency[i:i + batch], positions[i:i + batch]) for i in chunks])
    reference = results[1, 1]
    assert np.abs(reference).max() > 0.1  # the states are not all at rest
    for key, actions in results.items():
        assert np.array_equal(actions, reference), f"(threads, B) = {key}: max |difference| {np.abs(actions - reference).max()}"


@pytest.mark.parametrize("threads", [1, 2])
def test_pettingzoo_loop_and_batched_sim_agree(policy, threads, torch_threads):
    """Whole episodes: the PettingZoo loop one seed at a time, and one sim over all the seeds."""
    torch.set_num_threads(threads)
    config = CoverageConfig()
    seeds = SEEDS[:3]
    env = CoverageEnv(config=config)
    loop = []
    for seed in seeds:
        observations, infos = env.reset(seed=seed)
        policy.reset(env)
        trajectory = [env.positions]
        while env.agents:
            observations, _, _, _, infos = env.step(policy.act(observations, infos))
            trajectory.append(env.positions)
        loop.append(trajectory)
    sim = CoverageSim(config, n_envs=len(seeds))
    sim.reset(seeds=seeds)
    policy.reset_batch(sim)
    batched = [sim.positions.copy()]
    while not sim.truncated().all():
        sim.step(policy.act_batch(sim))
        batched.append(sim.positions.copy())
    loop, batched = np.array(loop), np.stack(batched, axis=1)
    assert loop.shape == batched.shape == (len(seeds), config.max_cycles + 1, config.n_robots, 2)
    assert np.array_equal(loop, batched)


def test_gnn_policy_follows_training_of_its_model(policy):
    """The policy's float64 copy of the weights is remade after the model's parameters change in place."""
    model = CoverageGNN(policy.model.config)
    model.load_state_dict(policy.model.state_dict())
    learner = GNNPolicy(model, action_gain=policy.action_gain)
    sim = CoverageSim(CoverageConfig(), n_envs=1)
    sim.reset(seeds=[10000])
    learner.reset_batch(sim)
    policy.reset_batch(sim)
    before = learner.act_batch(sim)
    assert np.array_equal(before, policy.act_batch(sim))
    with torch.no_grad():
        model.decoder[2].bias.add_(1.0)
    after = learner.act_batch(sim)
    assert not np.array_equal(after, before)
    fresh = GNNPolicy(model, action_gain=policy.action_gain)
    fresh.reset_batch(sim)
    assert np.array_equal(after, fresh.act_batch(sim))


def test_expert_leaves_torch_thread_count_alone():
    """In a fresh process (numba's threads start at the first parallel kernel): torch set to 1
    thread and asked for it, numba to 2, the expert plans and acts over a batch; torch still has 1
    thread. (torch's first call in a thread re-applies its setting; after that it reports OpenMP's.)"""
    script = textwrap.dedent(
        """
        import torch
        torch.set_num_threads(1)
        assert torch.get_num_threads() == 1
        from coverage_env.sim import CoverageSim
        from policies import ExpertPolicy
        sim = CoverageSim(n_envs=8)
        sim.reset(seeds=list(range(8)))
        expert = ExpertPolicy(n_runs=4, max_iterations=10)
        expert.reset_batch(sim)
        sim.step(expert.act_batch(sim))
        import numba
        print(torch.get_num_threads(), numba.get_num_threads())
        """
    )
    environment = {**os.environ, "NUMBA_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=environment, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "2"]
