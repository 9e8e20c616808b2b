"""Behaviour cloning of the GNN controller (DAgger builds on it: `imitation.dagger`).

`train_bc` fits `CoverageGNN` to expert labels with the paper's MSE loss
E ||u^G(x; G) - u^E||² (Adam, lr 1e-4 by default as in the paper), holds out whole episodes for
validation, keeps the best-validation weights, logs every epoch to CSV (and TensorBoard if asked)
and is seeded.

Training data with NaN or inf features, positions or labels raises `ValueError` before training;
a NaN or inf training loss, weight or validation loss stops training with `TrainingDiverged`
(a `RuntimeError`), so no diverged model is returned.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from coverage_env.config import CoverageConfig, check_fields, is_int, is_real
from coverage_env.domain import Domain
from imitation.augment import Symmetry, symmetries, world_symmetries
from imitation.device import device_description, resolve_device
from policies.gnn import CoverageGNN, GNNConfig, shift_operator
from policies.rollout import rollout

SCHEDULES = ("constant", "cosine")
#: Values of `TrainConfig.augment`: the symmetries (`imitation.augment`) batches are mapped by.
AUGMENTATIONS = {"none": [], "flips": symmetries(square=False), "dihedral": symmetries(square=True)}
# Samples whose shift operators are computed at once (bounds the float64 temporaries).
_SHIFT_CHUNK = 65536


class TrainingDiverged(RuntimeError):
    """Training produced a NaN or inf loss or weight; the message names the epoch (and step)."""


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of behaviour cloning."""

    epochs: int = 30
    """Passes over the training split."""
    batch_size: int = 1024
    """Graphs (time steps) per gradient step. The paper does not give one; on a CPU, 1024 graphs of
    10 robots train more samples per second than 256 (both in `python -m benchmarks perf`)."""
    lr: float = 1e-4
    """Adam learning rate (the paper's)."""
    schedule: str = "constant"
    """Learning-rate schedule over the epochs: "constant", or "cosine" (from `lr` down to 0)."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    val_fraction: float = 0.1
    """Fraction of episodes held out for validation."""
    seed: int = 0
    """Seeds the split, the initial weights and the batch order."""
    threads: int | None = None
    """torch CPU threads (None: torch's default)."""
    augment: str = "none"
    """Data augmentation: each training batch is mapped by a symmetry drawn at random (seeded)
    from "flips" (the 4 mirror images, valid in any rectangle) or "dihedral" (all 8 symmetries of
    the square, for square worlds such as CoverageControl's); "none" uses the data as it is. A world
without those symmetries is refused (`symmetries`)."""

    def __post_init__(self) -> None:
        check_fields(self, {
            "schedule": (lambda v: v in SCHEDULES, f"must be one of {SCHEDULES}"),
            "augment": (lambda v: v in AUGMENTATIONS, f"must be one of {tuple(AUGMENTATIONS)}"),
            "epochs": (lambda v: is_int(v) and v >= 1, "must be an integer >= 1"),
            "batch_size": (lambda v: is_int(v) and v >= 1, "must be an integer >= 1"),
            "lr": (lambda v: is_real(v) and 0 < v < math.inf, "must be a finite number > 0"),
            "weight_decay": (lambda v: is_real(v) and 0 <= v < math.inf, "must be a finite number >= 0"),
            "val_fraction": (lambda v: is_real(v) and 0 <= v < 1, "must be in [0, 1)"),
        })

    def symmetries(self, env_config: CoverageConfig | None) -> list[Symmetry]:
        """The symmetries `augment` draws from, refused (`ValueError` naming one the world lacks)
        unless the world of `env_config`, the config the data was generated with, has them all
        (`imitation.augment.world_symmetries`)."""
        group = AUGMENTATIONS[self.augment]
        if not group:
            return group
        if env_config is None:
            raise ValueError(f"TrainConfig.augment={self.augment!r} needs the env config the data was generated "
                             "with (env_config=), to check that its world has these symmetries")
        world = world_symmetries(env_config)
        missing = [s for s in group if s not in world]
        if missing:
            shape = "x".join(str(n) for n in Domain.from_config(env_config).shape)
            fitting = [name for name, other in AUGMENTATIONS.items() if all(s in world for s in other)]
            raise ValueError(f"TrainConfig.augment={self.augment!r}: the data's world ({shape}-pixel domain"
                             f"{' and its fixed density' if env_config.density is not None else ''}) does not map "
                             f"onto itself under {missing[0]}; augmentations it allows: {fitting}")
        return group


@dataclass
class TrainResult:
    """What `train_bc` returns: the best model and its training record."""

    model: CoverageGNN
    best_val_loss: float
    best_epoch: int
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    samples: int = 0
    device: str = "cpu"
    """Where it trained (`imitation.device.device_description`)."""

    def summary(self) -> dict[str, Any]:
        return {
            "best_val_loss": self.best_val_loss, "best_epoch": self.best_epoch, "seconds": round(self.seconds, 2),
            "train_samples": self.samples, "epochs": len(self.history),
            "final_train_loss": self.history[-1]["train_loss"] if self.history else None, "device": self.device,
        }


@dataclass
class Samples:
    """Training samples, one graph (an env's state) each: what `tensors` returns."""

    features: torch.Tensor
    """(G, N, F) float32 node features."""
    shift: torch.Tensor
    """(G, N, N) float32 shift operators."""
    labels: torch.Tensor
    """(G, N, 2) float32 expert actions."""
    episodes: np.ndarray
    """(G,) the episode each sample comes from (validation holds out whole episodes)."""
    maps: torch.Tensor | None = None
    """(G, N, C, S, S) float16 map observations, for a model with perception; else None."""

    def batch(self, index: torch.Tensor, device: torch.device | None = None) -> tuple[torch.Tensor, ...]:
        """(features, shift, labels, maps as float32 or None) of the samples `index`, on `device`
        (None: where the samples are)."""
        maps = None if self.maps is None else self.maps[index].to(device).float()
        return self.features[index].to(device), self.shift[index].to(device), self.labels[index].to(device), maps


def tensors(data: dict[str, np.ndarray], model_config: GNNConfig) -> Samples:
    """Flatten episodes x steps into the `Samples` a model of `model_config` trains on.

    With ``area_offsets`` the features are [p - c, m, p - g], and `data` must hold
    ``"area_offsets"`` (`imitation.dataset.with_area_offsets`); with perception it must hold
    ``"maps"`` (a dataset of an ``obs_mode="maps"`` config). NaN or inf values in the arrays used
    raise `ValueError` naming the array and how many there are.
    """
    e, t, n = data["features"].shape[:3]
    features = data["features"]
    area_offsets, shift_scale = model_config.area_offsets, model_config.shift_scale
    if area_offsets and "area_offsets" not in data:
        raise ValueError("this GNN takes area offsets, but the data has none: add them with "
                         "imitation.dataset.with_area_offsets(data, env_config)")
    if model_config.takes_maps and "maps" not in data:
        raise ValueError("this GNN takes maps (perception='cnn'), but the data has none: generate it with a "
                         "config whose obs_mode is 'maps'")
    used = ("features", "positions", "actions", *(("area_offsets",) if area_offsets else ()),
            *(("maps",) if model_config.takes_maps else ()))
    for name in used:
        bad = int(np.count_nonzero(~np.isfinite(data[name])))
        if bad:
            raise ValueError(f"training data: {bad} of the {data[name].size} values of {name!r} are NaN or inf")
    if area_offsets:
        features = np.concatenate([features, data["area_offsets"]], axis=-1)
    features = torch.from_numpy(features.reshape(e * t, n, features.shape[-1]).astype(np.float32))
    adjacency = data["adjacency"].reshape(e * t, n, n)
    positions = data["positions"].reshape(e * t, n, 2)
    shift = torch.empty(e * t, n, n)
    for begin in range(0, e * t, _SHIFT_CHUNK):
        end = begin + _SHIFT_CHUNK
        shift[begin:end] = shift_operator(adjacency[begin:end], positions[begin:end], shift_scale)
    labels = torch.from_numpy(data["actions"].reshape(e * t, n, 2).astype(np.float32))
    maps = None
    if model_config.takes_maps:
        maps = torch.from_numpy(np.ascontiguousarray(data["maps"], dtype=np.float16).reshape(e * t, n, *data["maps"].shape[3:]))
    return Samples(features, shift, labels, np.repeat(np.arange(e), t), maps)


def train_bc(
    data: dict[str, np.ndarray],
    architecture: GNNConfig | None = None,
    config: TrainConfig | None = None,
    model: CoverageGNN | None = None,
    log_csv: Path | None = None,
    tensorboard: Path | None = None,
    progress: bool = True,
    env_config: CoverageConfig | None = None,
    device: str | torch.device = "cpu",
) -> TrainResult:
    """Fit a GNN (a new one of `architecture`, or continue `model`) to the expert labels in `data`,
    generated with `env_config` (needed with ``config.augment``, `TrainConfig.symmetries`).

    The network trains on `device` (`imitation.device.resolve_device`; the samples stay in host
    memory and go there batch by batch) and is returned on the CPU.

    Raises `TrainingDiverged` as soon as a training loss, the weights after a step, or a
    validation loss is NaN or inf.
    """
    config = config or TrainConfig()
    group = config.symmetries(env_config)
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    device = resolve_device(device)
    model = (model if model is not None else CoverageGNN(architecture or GNNConfig())).to(device)
    samples = tensors(data, model.config)
    train_index, val_index = _split(samples.episodes, config)
    optimizer = _adam(model, config)
    steps_per_epoch = math.ceil(len(train_index) / config.batch_size)
    scheduler = (torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs * steps_per_epoch)
                 if config.schedule == "cosine" else None)
    writer = tensorboard_writer(tensorboard)
    log = _CsvLog(log_csv)
    best = {"loss": math.inf, "epoch": -1, "state": None}
    history = []
    start = time.perf_counter()
    bar = tqdm(range(config.epochs), desc="BC epochs", unit="epoch", disable=not progress)
    for epoch in bar:
        tick = time.perf_counter()
        model.train()
        permutation = train_index[torch.randperm(len(train_index), generator=generator)]
        total = 0.0
        for step, begin in enumerate(range(0, len(permutation), config.batch_size)):
            batch = permutation[begin : begin + config.batch_size]
            loss = _mse(model, *_augmented(samples.batch(batch, device), group, generator))
            loss_value = float(loss.detach())
            if not math.isfinite(loss_value):
                raise TrainingDiverged(f"training diverged at epoch {epoch}, step {step}: the training loss is {loss_value}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            nonfinite = nonfinite_parameters(model)
            if nonfinite:
                raise TrainingDiverged(f"training diverged at epoch {epoch}, step {step}: the step made weights "
                                       f"NaN or inf: {', '.join(nonfinite)}")
            if scheduler is not None:
                scheduler.step()
            total += loss_value * len(batch)
        train_loss = total / max(len(permutation), 1)
        seconds = time.perf_counter() - tick
        val_loss = evaluate_loss(model, samples, val_index) if len(val_index) else train_loss
        if not math.isfinite(val_loss):
            raise TrainingDiverged(f"training diverged at epoch {epoch}: the validation loss is {val_loss}")
        row = {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss, "seconds": seconds,
               "samples_per_s": len(permutation) / seconds, "lr": optimizer.param_groups[0]["lr"]}
        history.append(row)
        log.write(row)
        if writer is not None:
            writer.add_scalar("loss/train", train_loss, epoch)
            writer.add_scalar("loss/val", val_loss, epoch)
        if val_loss < best["loss"]:
            best = {"loss": val_loss, "epoch": epoch, "state": {k: v.clone() for k, v in model.state_dict().items()}}
        bar.set_postfix(train=f"{train_loss:.4f}", val=f"{val_loss:.4f}")
    if best["state"] is not None:
        model.load_state_dict(best["state"])
    if writer is not None:
        writer.close()
    model.eval().cpu()
    return TrainResult(model, best["loss"], best["epoch"], history, time.perf_counter() - start, len(train_index),
                       device_description(device))


def _augmented(batch: tuple[torch.Tensor, ...], group: list[Symmetry], generator: torch.Generator) -> tuple:
    """`batch` (features, shift, labels, maps) mapped by a random symmetry of `group` (none: as it is)."""
    if not group:
        return batch
    symmetry = group[int(torch.randint(len(group), (1,), generator=generator))]
    features, shift, labels, maps = batch
    return (symmetry.features(features), shift, symmetry.vectors(labels),
            None if maps is None else symmetry.maps(maps))


def _split(episodes: np.ndarray, config: TrainConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(training, validation) sample indices: a seeded `config.val_fraction` of the episodes (at
    least one when the fraction is > 0, none when there is a single episode) is held out."""
    n_episodes = int(episodes.max()) + 1
    order = np.random.default_rng(config.seed).permutation(n_episodes)
    n_val = int(round(config.val_fraction * n_episodes)) if n_episodes > 1 else 0
    n_val = min(max(n_val, 1 if config.val_fraction > 0 and n_episodes > 1 else 0), n_episodes - 1)
    val_mask = np.isin(episodes, order[:n_val])
    return torch.from_numpy(np.flatnonzero(~val_mask)), torch.from_numpy(np.flatnonzero(val_mask))


def nonfinite_parameters(model: CoverageGNN) -> list[str]:
    """``"name (count values)"`` for every parameter of `model` holding NaN or inf."""
    return [f"{name} ({int((~torch.isfinite(p)).sum())} values)"
            for name, p in model.named_parameters() if not bool(torch.isfinite(p).all())]


def validation_loss(model: CoverageGNN, data: dict[str, np.ndarray], config: TrainConfig) -> float:
    """Mean squared error of `model` on the episodes of `data` that `train_bc` with `config` holds
    out for validation (all of `data` when it holds out none, as `train_bc` does)."""
    samples = tensors(data, model.config)
    train_index, val_index = _split(samples.episodes, config)
    return evaluate_loss(model, samples, val_index if len(val_index) else train_index)


def _adam(model: CoverageGNN, config: TrainConfig) -> torch.optim.Adam:
    """Adam, with the fused CPU kernel where this torch has it (same update, one kernel for all
    parameters)."""
    try:
        return torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)
    except RuntimeError:
        return torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)


def evaluate_loss(model: CoverageGNN, samples: Samples, index: torch.Tensor, batch_size: int = 4096) -> float:
    """Mean squared error of `model` on the `samples` of `index`."""
    model.eval()
    if samples.maps is not None:  # bounds the float32 copies of the maps
        batch_size = max(1, min(batch_size, 65536 // samples.features.shape[1]))
    total = 0.0
    device = next(model.parameters()).device
    with torch.no_grad():
        for begin in range(0, len(index), batch_size):
            batch = index[begin : begin + batch_size]
            total += float(_mse(model, *samples.batch(batch, device))) * len(batch)
    return total / len(index)


def _mse(model: CoverageGNN, features, shift, labels, maps=None) -> torch.Tensor:
    return ((model(features, shift, maps=maps) - labels) ** 2).sum(-1).mean()


def final_rewards(policy: Any, env_config: CoverageConfig, seeds: Sequence[int]) -> np.ndarray:
    """(len(seeds),) coverage reward J at the end of one episode per seed, driven by `policy`."""
    return rollout(policy, env_config, seeds, record=("reward",))["reward"][:, -1]


def final_reward(policy: Any, env_config: CoverageConfig, seeds: Sequence[int]) -> float:
    """Mean coverage reward J at the end of one episode per seed, driven by `policy`."""
    return float(final_rewards(policy, env_config, seeds).mean())


class _CsvLog:
    def __init__(self, path: Path | None) -> None:
        self.path = Path(path) if path is not None else None
        self.started = False

    def write(self, row: dict) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a" if self.started else "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(row))
            if not self.started:
                writer.writeheader()
            writer.writerow(row)
        self.started = True


def tensorboard_writer(folder: Path | None):
    """A TensorBoard `SummaryWriter` logging to `folder` (None: no logging); `ValueError` when the
    tensorboard package is missing."""
    if folder is None:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as error:
        raise ValueError("TensorBoard logging needs the tensorboard package: pip install tensorboard") from error
    return SummaryWriter(str(folder))

