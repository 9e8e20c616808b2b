"""DAgger for the GNN controller (beyond the paper): roll out the current GNN, relabel the visited
states with the expert, aggregate them with the data so far and retrain by behaviour cloning
(`imitation.train.train_bc`)."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from coverage_env.cli import fraction, nonnegative_int, positive_float, positive_int
from coverage_env.config import CoverageConfig, check_fields, is_int, is_real
from coverage_env.seeds import DAGGER, VALIDATION
from imitation.dataset import make_expert, rollout, save_aggregate, with_area_offsets
from imitation.train import (
    TrainConfig,
    TrainingDiverged,
    TrainResult,
    final_reward,
    train_bc,
    validation_loss,
)
from policies.gnn import CoverageGNN, GNNPolicy


@dataclass(frozen=True)
class DaggerConfig:
    """The DAgger settings of ``python -m imitation dagger``, each an option of it (``--rounds``, ...)."""

    rounds: int = field(default=3, metadata={"type": positive_int})
    """DAgger rounds."""
    episodes_per_round: int = field(default=500, metadata={"type": positive_int})
    """Rollouts of the current GNN per round, relabelled by the expert."""
    first_seed: int = field(default=DAGGER.first, metadata={"type": nonnegative_int})
    """Seed of the first rollout (keep apart from the data's seeds)."""
    beta: float = field(default=0.0, metadata={"type": fraction})
    """Round i drives with the expert with probability beta^(i+1) (0: the GNN alone)."""
    validation_episodes: int = field(default=0, metadata={"type": nonnegative_int})
    """Score every round by mean final J on this many validation episodes and keep the best (0: the last)."""
    validation_first_seed: int = field(default=VALIDATION.first, metadata={"type": nonnegative_int})
    """Seed of the first validation episode."""
    action_gain: float = field(default=1.0, metadata={"type": positive_float})
    """Gain on the GNN's outputs while it drives and is scored (1, the raw outputs: with the shipped
    models' gains in the loop DAgger made them worse); choose the deployed gain afterwards with `gain`."""

    def __post_init__(self) -> None:
        count = (lambda v: is_int(v) and v >= 0, "must be an integer >= 0")
        check_fields(self, {
            "rounds": (lambda v: is_int(v) and v >= 1, "must be an integer >= 1"),
            "episodes_per_round": (lambda v: is_int(v) and v >= 1, "must be an integer >= 1"),
            "first_seed": count, "validation_episodes": count, "validation_first_seed": count,
            "beta": (lambda v: is_real(v) and 0 <= v <= 1, "must be in [0, 1]"),
            "action_gain": (lambda v: is_real(v) and 0 < v < math.inf, "must be a finite number > 0"),
        })

    def rollout_seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.rounds * self.episodes_per_round)

    def validation_seeds(self) -> range:
        return range(self.validation_first_seed, self.validation_first_seed + self.validation_episodes)


def dagger(
    model: CoverageGNN,
    base_data: dict[str, np.ndarray],
    env_config: CoverageConfig,
    rounds: int,
    episodes_per_round: int,
    first_seed: int,
    out: Path,
    train_config: TrainConfig | None = None,
    expert: dict | None = None,
    beta: float = 0.0,
    validation_seeds: Sequence[int] = (),
    log_csv: Path | None = None,
    tensorboard: Path | None = None,
    action_gain: float = 1.0,
    progress: bool = True,
    sample_every: int = 1,
    edge_radius: float | None = None,
    device: str | torch.device = "cpu",
) -> tuple[TrainResult, list[dict]]:
    """DAgger: per round, roll out the current GNN on fresh seeds, label its states with the
    expert, add them to the aggregate (saved under ``out/round-XX``) and retrain on everything.

    In round i (from 0) each environment step is driven by the expert with probability
    beta^(i+1), else by the GNN (beta = 0: the GNN alone). With `validation_seeds`, every round's
    model and the initial one (recorded as round -1) are scored by their mean final J on those
    episodes (keep them apart from training and test seeds) and the best is returned; otherwise
    the last round's; when that is the initial model, its result's ``best_val_loss`` is its
    `validation_loss` on `base_data` and ``best_epoch`` is -1. Round i's training is logged to
    ``<log_csv stem>-round-<i>.csv`` and ``<tensorboard>/round-<i>`` when those are given. The
    GNN drives and is scored with `action_gain` and the model's `edge_radius` (a checkpoint's
    ``metadata["edge_radius"]``; see `policies.gnn.GNNPolicy`). `expert` is the
    dataset's expert settings (`imitation.dataset.make_expert`); every `sample_every`-th visited
    state is kept (as `imitation.dataset.generate` does). `rounds` and
    `episodes_per_round` must be integers >= 1; a round whose training diverges raises
    `TrainingDiverged` naming the round. Every round trains on `device` (`train_bc`); the rollouts
    and the validation run the CPU's float64 `GNNPolicy`.
    """
    for name, value in (("rounds", rounds), ("episodes_per_round", episodes_per_round)):
        if not (is_int(value) and value >= 1):
            raise ValueError(f"dagger: {name}={value!r}: must be an integer >= 1")
    train_config = train_config or TrainConfig()
    train_config.symmetries(env_config)  # refuses an augmentation the world lacks before any rollout
    if model.config.area_offsets and "area_offsets" not in base_data:
        base_data = with_area_offsets(base_data, env_config)
    aggregate = _Aggregate(base_data, rounds * episodes_per_round)
    base_episodes = aggregate.count
    del base_data  # the aggregate holds the only copy once the caller holds none
    record = []

    def validation_reward(candidate: CoverageGNN) -> float:
        return final_reward(GNNPolicy(candidate, action_gain=action_gain, edge_radius=edge_radius), env_config,
                            validation_seeds)

    best_reward = validation_reward(model) if validation_seeds else -math.inf
    best: tuple[CoverageGNN, TrainResult | None] = (copy.deepcopy(model), None)
    if validation_seeds:
        record.append({"round": -1, "episodes": base_episodes, "validation_final_reward": best_reward})
    for round_index in range(rounds):
        seeds = list(range(first_seed + round_index * episodes_per_round, first_seed + (round_index + 1) * episodes_per_round))
        labeler = make_expert(expert)
        share = beta ** (round_index + 1) if beta > 0 else 0.0
        learner = GNNPolicy(model, action_gain=action_gain, edge_radius=edge_radius)
        driver = MixedDriver(labeler, learner, share, seed=round_index)
        visited = rollout(env_config, seeds, labeler, driver=driver, sample_every=sample_every)
        save_aggregate(Path(out) / f"round-{round_index:02d}", visited, env_config, expert or {}, sample_every,
                       note={"dagger_round": round_index, "expert_share": share})
        if model.config.area_offsets:
            visited = with_area_offsets(visited, env_config)
        aggregate.add(visited)
        merged = aggregate.first(aggregate.count)
        tag = f"round-{round_index:02d}"
        round_csv = None if log_csv is None else Path(log_csv).with_name(f"{Path(log_csv).stem}-{tag}.csv")
        round_board = None if tensorboard is None else Path(tensorboard) / tag
        try:
            result = train_bc(merged, config=train_config, model=model, log_csv=round_csv, tensorboard=round_board,
                              progress=progress, env_config=env_config, device=device)
        except TrainingDiverged as error:
            raise TrainingDiverged(f"DAgger round {round_index}: {error}") from error
        model = result.model
        entry = {"round": round_index, "episodes": len(merged["seeds"]), "expert_share": share, **result.summary()}
        if validation_seeds:
            entry["validation_final_reward"] = validation_reward(model)
            if entry["validation_final_reward"] > best_reward:
                best_reward, best = entry["validation_final_reward"], (copy.deepcopy(model), result)
        else:
            best = (model, result)
        record.append(entry)
    best_model, best_result = best
    if best_result is None:
        best_result = TrainResult(best_model, validation_loss(best_model, aggregate.first(base_episodes), train_config), -1)
    best_result.model = best_model
    return best_result, record


class _Aggregate:
    """DAgger's growing data set, allocated once for the base data and every round's episodes, so
    that adding a round copies only that round (data with maps is large); `first` gives the
    episodes so far as views."""

    def __init__(self, base: dict[str, np.ndarray], extra_episodes: int) -> None:
        self.count = len(base["seeds"])
        self.arrays = {name: np.empty((self.count + extra_episodes,) + array.shape[1:], array.dtype)
                       for name, array in base.items()}
        for name, array in base.items():
            self.arrays[name][: self.count] = array

    def add(self, episodes: dict[str, np.ndarray]) -> None:
        added = len(episodes["seeds"])
        for name, target in self.arrays.items():
            target[self.count : self.count + added] = episodes[name]
        self.count += added

    def first(self, count: int) -> dict[str, np.ndarray]:
        """The first `count` episodes, as views."""
        return {name: array[:count] for name, array in self.arrays.items()}


class MixedDriver:
    """Drives each environment, at each step, with the expert's action with probability `share`,
    else with the learner's (both follow the batched policy protocol; the expert is already reset
    as the labeler)."""

    def __init__(self, expert: Any, learner: Any, share: float, seed: int = 0) -> None:
        self.expert, self.learner, self.share = expert, learner, share
        self.rng = np.random.default_rng(seed)

    def reset_batch(self, sim: Any) -> None:
        self.learner.reset_batch(sim)

    def act_batch(self, sim: Any) -> np.ndarray:
        learned = self.learner.act_batch(sim)
        if self.share <= 0:
            return learned
        chosen = self.rng.random(sim.n_envs) < self.share
        return np.where(chosen[:, None, None], self.expert.act_batch(sim), learned)
