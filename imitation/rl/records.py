"""What a PPO run writes besides its model's weights: the state file it resumes from (with the
record of the run, checked on resume), the CSV log, the learning curve and the checkpoint's
metadata."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import torch

from coverage_env.config import CoverageConfig
from coverage_env.files import atomic_write
from imitation.provenance import checkpoint_metadata
from imitation.rl.config import RLConfig
from policies.gnn import CoverageGNN
from policies.gnn.checkpoint import _weights_sha256

if TYPE_CHECKING:
    from imitation.rl.ppo import RLResult

#: The RLConfig fields a resumed run may change: its budget.
BUDGET = ("iterations", "minutes")
#: The arrays of a state file besides its ``meta_json``.
_STATE_TENSORS = ("actor", "critic", "actor_optimizer", "critic_optimizer", "initial", "torch_rng", "best_state")


def run_record(model: CoverageGNN, env_config: CoverageConfig, config: RLConfig, initial_gain: float = 1.0,
               edge_radius: float | None = None) -> dict:
    """What a PPO run is, as its state file records it (JSON): its RLConfig less the `BUDGET`, the
    env config, the architecture, the sha256 of the initial weights (before `initial_gain` is
    folded in), the initial gain, the edge radius and the validation seeds. `ValueError` for a
    model PPO cannot train: one with perception (the TorchRL env gives no map observations)."""
    if model.config.takes_maps:
        raise ValueError(f"PPO cannot train a GNN with perception (perception={model.config.perception!r}): the "
                         "TorchRL env gives no map observations; fine-tune a model without perception")
    settings = {name: value for name, value in asdict(config).items() if name not in BUDGET}
    return json.loads(json.dumps({
        "rl_config": settings, "env_config": env_config.to_json(), "architecture": model.config.to_dict(),
        "initial_weights_sha256": _weights_sha256(model.state_dict()), "initial_gain": float(initial_gain),
        "edge_radius": edge_radius, "validation_seeds": list(config.validation_seeds)}))


def read_state(path: Path, record: dict) -> dict:
    """The state file `path` of a run whose `run_record` is `record`, to resume from: its tensors
    and its ``"meta"`` (the run's progress). `ValueError`, one line naming the file, for a file
    that cannot be read or lacks a part, or one written by a run that differs from `record`
    (naming every differing field: anything but the budget)."""
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as error:  # noqa: BLE001 - any unreadable file is the same refusal
        raise ValueError(f"{path}: not a readable PPO state file ({first_line(error)}); delete it to start "
                         "over") from None
    missing = [key for key in (*_STATE_TENSORS, "meta_json") if not isinstance(saved, dict) or key not in saved]
    if missing:
        raise ValueError(f"{path}: not a PPO state file: it lacks {missing}; delete it to start over")
    try:
        meta = json.loads(saved["meta_json"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: the state file's meta_json is not JSON ({error}); delete it to start over") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("record"), dict):
        raise ValueError(f"{path}: the state file records no run (written by an older version); delete it to start "
                         "over")
    differences = _differences(meta.pop("record"), record)
    if differences:
        raise ValueError(f"{path} is the state of another run: it differs in {'; '.join(differences)} (only "
                         f"{' and '.join(BUDGET)} may change on --resume); delete it or choose another --out")
    return {**{key: saved[key] for key in _STATE_TENSORS}, "meta": meta}


def _differences(saved: dict, wanted: dict, prefix: str = "") -> list[str]:
    """``"field (saved value in the state file, wanted value now)"`` for every leaf that differs."""
    out = []
    for key in sorted(set(saved) | set(wanted)):
        have, want = saved.get(key), wanted.get(key)
        if isinstance(have, dict) and isinstance(want, dict):
            out += _differences(have, want, f"{prefix}{key}.")
        elif have != want:
            out.append(f"{prefix}{key} ({have!r} in the state file, {want!r} now)")
    return out


def first_line(error: BaseException) -> str:
    """The first line of `error`'s message (its type's name when it has none)."""
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def save_state(path: Path, net, critic_net, optimizers, initial, state: dict, record: dict) -> None:
    """Write the state file `path` atomically: the actor, critic, optimizers, initial model, torch's
    RNG state, the best weights, and as JSON the run's progress `state` with its `record`."""
    meta = {**{k: v for k, v in state.items() if k != "best_state"}, "record": record}
    blob = {"actor": net.state_dict(), "critic": critic_net.state_dict(), "actor_optimizer": optimizers[0].state_dict(),
            "critic_optimizer": optimizers[1].state_dict(),
            "initial": initial.state_dict(), "torch_rng": torch.get_rng_state(), "best_state": state["best_state"],
            "meta_json": json.dumps(meta)}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        torch.save(blob, handle)


def snapshot(model: CoverageGNN) -> dict[str, torch.Tensor]:
    """A copy of `model`'s weights (the best ones so far)."""
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


_CSV_FIELDS = ["iteration", "env_steps", "seconds", "train_final_reward", "validation_final_reward", "loss_objective",
               "loss_critic", "loss_entropy", "loss_bc", "std", "lr", "bc_coef", "collect_s", "update_s",
               "update_samples_per_s"]


def append_csv(path: Path | None, row: dict, first: bool) -> None:
    """Append `row` to the CSV log `path` (none: no log); `first` starts the file with its header."""
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = first or not path.exists()
    with open(path, "w" if new else "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=_CSV_FIELDS, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)


def rewrite_csv(path: Path, history: list[dict]) -> None:
    """The CSV of a resumed run: the rows up to its last saved state (later ones are redone)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=_CSV_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in history:
        writer.writerow(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue().encode())


def learning_curve(history: Sequence[dict], levels: dict, path: Path, title: str) -> None:
    """PNG: validation mean final J vs env steps, with the `levels` (Lloyd, expert) drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = [(row["env_steps"], row["validation_final_reward"]) for row in history
              if row.get("validation_final_reward") not in ("", None)]
    train = [(row["env_steps"], row["train_final_reward"]) for row in history if "train_final_reward" in row]
    fig, axis = plt.subplots(figsize=(7, 4))
    if train:
        axis.plot(*zip(*train), color="0.7", lw=1, label="training episodes (sampled actions)")
    if points:
        axis.plot(*zip(*points), "o-", color="C0", label="validation (mean action)")
    for (name, value), colour in zip(sorted(levels.items()), ("C1", "C2", "C3")):
        axis.axhline(value, ls="--", color=colour, label=f"{name} {value:.1f}")
    axis.set_xlabel("env steps (one step moves all N robots of one env)")
    axis.set_ylabel("mean final J")
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def rl_metadata(env_config: CoverageConfig, result: RLResult, config: RLConfig, command: str,
                initial_checkpoint: str | None, initial_metadata: dict | None, initial_gain: float,
                edge_radius: float | None = None) -> dict:
    """The checkpoint metadata of an RL model (`imitation.provenance.checkpoint_metadata`): its own
    episodes as the data, gain 1 (the initial gain is folded in), the model's `edge_radius`, the
    initial checkpoint with its weights' sha256, training and data, and "rl"."""
    episodes = result.env_steps // env_config.max_cycles
    data = {"episodes": episodes, "seed_ranges": [[seeds.start, seeds.stop - 1] for seeds in config.training_seeds(episodes)],
            "samples": result.env_steps * env_config.n_robots, "folders": []}
    initial_metadata = initial_metadata or {}
    extra = {
        "initial_checkpoint": initial_checkpoint,
        "initial_weights_sha256": initial_metadata.get("weights_sha256"),
        "initial_training": initial_metadata.get("training"),
        "initial_data": initial_metadata.get("data"),
        "rl": {"algorithm": "PPO (TorchRL ClipPPOLoss, GAE), GNN actor, centralized MLP critic",
               "initial_gain_folded": initial_gain, "validation_seeds": list(config.validation_seeds),
               "levels_on_validation": result.levels,
               "curve": [{k: row[k] for k in ("env_steps", "validation_final_reward")}
                         for row in result.history if row.get("validation_final_reward") not in ("", None)]},
        "selection": f"best mean final J on {config.validation_seeds[1]} validation episodes (seeds from "
                     f"{config.validation_seeds[0]}), checked every {config.eval_every} iterations (the start included)",
    }
    return checkpoint_metadata(env_config.replace(reward_mode="coverage"), data, result, config, command,
                               {"action_gain": 1.0, "edge_radius": edge_radius}, extra)
