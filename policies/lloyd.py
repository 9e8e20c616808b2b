"""Lloyd's limited-range law (Cortés et al.): each robot moves toward the centroid of its
Voronoi cell ∩ sensing disk, from its own observation [p - c, m] only."""

from __future__ import annotations

from typing import Any

import numpy as np

from coverage_env.sim import CoverageSim, limit_speed
from policies.base import features_of

LLOYD_MODES = ("clip", "gradient")


class LloydPolicy:
    """u_i = clip(gain · (c_i - p_i), max_speed) (``mode="clip"``, default), or the paper's
    gradient form u_i = 2 · gain · m_i · (c_i - p_i) (``mode="gradient"``), limited to max_speed.

    Decentralized: it reads nothing but each robot's observation (and the speed limit, which a
    robot knows about itself). A robot whose cell ∩ disk is empty has c = p and stays put.
    """

    def __init__(self, gain: float = 1.0, mode: str = "clip") -> None:
        if mode not in LLOYD_MODES:
            raise ValueError(f"mode={mode!r}: must be one of {LLOYD_MODES}")
        if not gain > 0:
            raise ValueError(f"gain={gain!r}: must be > 0")
        self.gain = float(gain)
        self.mode = mode
        self.max_speed = np.inf

    def reset(self, env: Any) -> None:
        self.max_speed = env.config.max_speed

    def act(self, observations: dict[str, Any], infos: dict[str, dict]) -> dict[str, np.ndarray]:
        agents = list(observations)
        features = np.stack([features_of(observations[agent]) for agent in agents])
        actions = self._law(features)
        return dict(zip(agents, actions))

    def reset_batch(self, sim: CoverageSim) -> None:
        self.max_speed = sim.config.max_speed

    def act_batch(self, sim: CoverageSim) -> np.ndarray:
        return self._law(sim.features())

    def _law(self, features: np.ndarray) -> np.ndarray:
        offset = -features[..., :2].astype(np.float64)
        if self.mode == "gradient":
            offset = 2.0 * features[..., 2:3].astype(np.float64) * offset
        return limit_speed(self.gain * offset, self.max_speed, np.float32)
