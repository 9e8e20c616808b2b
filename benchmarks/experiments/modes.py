"""The sizes of a run of the paper experiments: `Mode` and the three `MODES` (full, quick, tiny;
the table of `benchmarks.experiments`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from benchmarks.models import TrainingSizes
from imitation.train import TrainConfig
from policies.expert import N_RUNS


@dataclass(frozen=True)
class Mode:
    """Sizes of one run (see the module docstring's table)."""

    name: str
    trials: int
    sizes: TrainingSizes
    max_cycles: int | None = None
    """Episode length override (None: the paper's T = 64)."""
    candidates: int = 10
    """Episodes considered per qualitative scene (the one of median reward advantage is drawn)."""
    expert: tuple[tuple[str, Any], ...] = (("n_runs", N_RUNS),)
    """`ExpertPolicy` keyword arguments of the evaluated expert."""
    use_shipped: bool = True
    scale_up: int = 1000
    """Team size of the scale-up case of exp3 and exp4 (`benchmarks.swarm.swarm_config` worlds)."""


MODES = {
    "full": Mode("full", 100, TrainingSizes(episodes=2000, train=TrainConfig(epochs=40, batch_size=256, lr=1e-3))),
    "quick": Mode("quick", 20, TrainingSizes(episodes=120, expert_runs=8,
                                             train=TrainConfig(epochs=12, batch_size=256, lr=1e-3)),
                  candidates=5),
    "tiny": Mode("tiny", 2, TrainingSizes(episodes=4, shard_size=4, expert_runs=2, expert_iterations=20, workers=1,
                                          train=TrainConfig(epochs=1, batch_size=32, lr=1e-3)),
                 max_cycles=6, candidates=2, expert=(("n_runs", 2), ("max_iterations", 20)), use_shipped=False,
                 scale_up=40),
}

