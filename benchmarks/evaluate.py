"""The evaluation every experiment uses.

`evaluate(policy, config, seeds)` runs one episode per seed over batched `CoverageSim`s
(`policies.rollout.rollout`) and records J and the fraction of peaks covered at every step
(t = 0 .. T). An environment reset with seed s has the same density and start for every policy, so
controllers are compared on identical initial conditions. `evaluate_env` does the same through the
plain PettingZoo loop, the reference the batched path is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv
from policies.rollout import rollout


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
    """Run `policy` for one episode per seed over batches of `batch_size` environments; `progress`
    as in `policies.rollout.rollout`."""
    arrays = rollout(policy, config, seeds, record=("reward", "peaks"), batch_size=batch_size, progress=progress)
    return Evaluation(arrays["seeds"], arrays["reward"], arrays["peaks"])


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

