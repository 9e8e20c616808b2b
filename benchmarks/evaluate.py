"""The evaluation loop every experiment uses.

`evaluate(policy, config, seeds)` runs one episode per seed over a batched `CoverageSim` and
records J and the fraction of peaks covered at every step (t = 0 .. T). `trajectories(policy, config,
seeds)` keeps the robots' positions at every step instead. An environment reset with
seed s has the same density and start for every policy, so controllers are compared on identical
initial conditions. `evaluate_env` does the same through the plain PettingZoo loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from tqdm.auto import tqdm

from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv
from coverage_env.sim import CoverageSim


@dataclass(frozen=True)
class Evaluation:
    """Per-episode, per-step results of one controller.

    Attributes:
        seeds: (E,) episode seeds.
        rewards: (E, T + 1) coverage reward J at t = 0 .. T.
        peaks: (E, T + 1) fraction of peaks within sensing range at t = 0 .. T.
    """

    seeds: np.ndarray
    rewards: np.ndarray
    peaks: np.ndarray

    @property
    def final_rewards(self) -> np.ndarray:
        """(E,) J at the last step."""
        return self.rewards[:, -1]

    @property
    def final_peaks(self) -> np.ndarray:
        """(E,) peaks covered at the last step."""
        return self.peaks[:, -1]

    def summary(self) -> dict[str, float]:
        """Mean and median final J and mean final peaks covered."""
        return {
            "mean_final_reward": float(self.final_rewards.mean()),
            "median_final_reward": float(np.median(self.final_rewards)),
            "mean_final_peaks_covered": float(np.nanmean(self.final_peaks)),
            "episodes": int(len(self.seeds)),
        }

    def to_json(self) -> dict[str, Any]:
        return {"seeds": self.seeds.tolist(), "rewards": self.rewards.tolist(), "peaks": self.peaks.tolist()}


def evaluate(
    policy: Any,
    config: CoverageConfig,
    seeds: Sequence[int],
    batch_size: int = 100,
    progress: bool | str = False,
) -> Evaluation:
    """Run `policy` for one episode per seed over batches of `batch_size` environments."""
    seeds = np.asarray(list(seeds), dtype=np.int64)
    steps = config.max_cycles
    rewards = np.empty((len(seeds), steps + 1))
    peaks = np.empty((len(seeds), steps + 1))
    label = progress if isinstance(progress, str) else type(policy).__name__
    bar = tqdm(total=len(seeds) * steps, desc=label, unit="step", disable=not progress, leave=False)
    for start in range(0, len(seeds), batch_size):
        chunk = seeds[start : start + batch_size]
        sim = CoverageSim(config, n_envs=len(chunk))
        sim.reset(seeds=chunk.tolist())
        policy.reset_batch(sim)
        rows = slice(start, start + len(chunk))
        rewards[rows, 0], peaks[rows, 0] = sim.reward, sim.peaks_covered()
        for t in range(1, steps + 1):
            sim.step(policy.act_batch(sim))
            rewards[rows, t], peaks[rows, t] = sim.reward, sim.peaks_covered()
            bar.update(len(chunk))
    bar.close()
    return Evaluation(seeds, rewards, peaks)


def evaluate_env(policy: Any, config: CoverageConfig, seeds: Sequence[int]) -> Evaluation:
    """As `evaluate`, one episode at a time through the PettingZoo `CoverageEnv` loop."""
    seeds = np.asarray(list(seeds), dtype=np.int64)
    rewards = np.empty((len(seeds), config.max_cycles + 1))
    peaks = np.empty_like(rewards)
    env = CoverageEnv(config=config)
    for e, seed in enumerate(seeds.tolist()):
        observations, infos = env.reset(seed=seed)
        policy.reset(env)
        rewards[e, 0], peaks[e, 0] = env.coverage_reward, env.peaks_covered()
        t = 0
        while env.agents:
            observations, _, _, _, infos = env.step(policy.act(observations, infos))
            t += 1
            rewards[e, t], peaks[e, t] = env.coverage_reward, env.peaks_covered()
    return Evaluation(seeds, rewards, peaks)


def trajectories(policy: Any, config: CoverageConfig, seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray, CoverageSim]:
    """Positions (E, T + 1, N, 2) and J (E, T + 1) of one episode per seed, and the final sim."""
    sim = CoverageSim(config, n_envs=len(seeds))
    sim.reset(seeds=list(seeds))
    policy.reset_batch(sim)
    positions, rewards = [sim.positions.copy()], [sim.reward.copy()]
    for _ in range(config.max_cycles):
        sim.step(policy.act_batch(sim))
        positions.append(sim.positions.copy())
        rewards.append(sim.reward.copy())
    return np.stack(positions, axis=1), np.stack(rewards, axis=1), sim
