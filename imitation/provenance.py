"""The provenance of a trained model: what its checkpoint records of how it was made and what it
needs to be used, and the checks a command runs against that record before any work.

A checkpoint of ``python -m imitation train``, ``dagger`` or ``rl`` holds (`checkpoint_metadata`,
the one builder the three share; `policies.gnn.save_checkpoint` adds the architecture, which
holds the perception and the input scalings, and the weights' checksum):

==================  ==========================================================================
key                 meaning
==================  ==========================================================================
``env_config``      the env config the model was trained on (the data's)
``data``            the data (`data_record`): folders, episodes, samples, seed ranges, the
                    expert that labelled it and its sampling
``training``        the training config and its result's summary
``command``         the command line that wrote it
``action_gain``     the gain on the network's outputs `GNNPolicy` deploys it with
``edge_radius``     the communication range its edge weights are relative to (None: absolute)
==================  ==========================================================================

`POLICY_SETTINGS` (``action_gain``, ``edge_radius``) are what `GNNPolicy.from_checkpoint` reads
besides the weights: DAgger and PPO carry them from the checkpoint they start from (`policy_settings`)
and drive, validate and record with them. A command that continues a checkpoint compares it with
what it is asked to do (`check_env_config`, `check_architecture_options`) and refuses a mismatch
naming the field; the seeds it draws go through `coverage_env.seeds.check_seed_use`, with the seeds
the checkpoint learned from (`learned_seeds`) or, for an evaluation, was trained or chosen on
(`used_seeds`).
"""

from __future__ import annotations

import math
from dataclasses import asdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from coverage_env.config import CoverageConfig, is_int, is_real
from policies.gnn import GNNConfig

#: The metadata keys `GNNPolicy.from_checkpoint` reads besides the weights and the architecture.
POLICY_SETTINGS = ("action_gain", "edge_radius")


def policy_settings(metadata: Mapping[str, Any], path: Path | str = "checkpoint") -> dict[str, Any]:
    """``{"action_gain": g, "edge_radius": r or None}`` of a checkpoint's `metadata` (gain 1 and no
    radius where it records none); `ValueError` naming `path` for a value that is not a finite
    number > 0."""
    settings = {"action_gain": metadata.get("action_gain", 1.0), "edge_radius": metadata.get("edge_radius")}
    for name, value in settings.items():
        if value is not None and not (is_real(value) and math.isfinite(value) and value > 0):
            raise ValueError(f"{path}: metadata {name}={value!r}: must be a finite number > 0")
    return {"action_gain": float(settings["action_gain"]),
            "edge_radius": None if settings["edge_radius"] is None else float(settings["edge_radius"])}


def checkpoint_metadata(env_config: CoverageConfig, data: dict, result: Any, config: Any, command: str,
                        policy: Mapping[str, Any], extra: dict | None = None) -> dict:
    """The metadata of a trained checkpoint (see the module doc): `data` a `data_record` (or PPO's
    own episodes), ``training`` the dataclass `config` with `result`'s ``summary()``, `policy` its
    `POLICY_SETTINGS`, `extra` what one command adds (DAgger's rounds, PPO's record)."""
    missing = [name for name in POLICY_SETTINGS if name not in policy]
    if missing:
        raise ValueError(f"checkpoint_metadata: policy settings {missing} missing")
    return {
        "env_config": env_config.to_json(),
        "data": data,
        "training": {**asdict(config), **result.summary()},
        "command": command,
        **{name: policy[name] for name in POLICY_SETTINGS},
        **(extra or {}),
    }


def data_record(folders: Sequence[Path], manifests: Sequence[dict]) -> dict:
    """The ``data`` of a checkpoint trained on the dataset `folders` (their checked `manifests`,
    `imitation.dataset.read_manifests`): folders, episodes, samples (graphs: the states kept),
    inclusive seed ranges, the expert's settings and the sampling."""
    from imitation.dataset import expert_settings

    ranges = [[m["first_seed"], m["first_seed"] + m["episodes"] - 1] for m in manifests]
    episodes = sum(m["episodes"] for m in manifests)
    config = CoverageConfig.from_json(manifests[0]["config"])
    sample_every = manifests[0].get("sample_every", 1)
    states = len(range(0, config.max_cycles, sample_every))
    return {"folders": [str(f) for f in folders], "episodes": episodes, "samples": episodes * states,
            "seed_ranges": ranges, "expert": expert_settings(manifests[0].get("expert")),
            "sample_every": sample_every}


def data_seeds(folders: Sequence[Path], manifests: Sequence[dict]) -> dict[str, range]:
    """The seeds of each dataset folder, named for `coverage_env.seeds.check_seed_use`."""
    return {f"data {folder}": range(m["first_seed"], m["first_seed"] + m["episodes"])
            for folder, m in zip(folders, manifests)}


def learned_seeds(metadata: Mapping[str, Any], path: Path | str) -> dict[str, range]:
    """The seed ranges a checkpoint records it was trained on (``data.seed_ranges``, inclusive
    pairs), named for `coverage_env.seeds.check_seed_use`; none where it records none. `ValueError`
    naming `path` for a record that is not a list of [first, last] integer pairs."""
    data = metadata.get("data")
    ranges = data.get("seed_ranges", []) if isinstance(data, dict) else []
    if not (isinstance(ranges, list) and all(isinstance(r, list) and len(r) == 2 and all(map(is_int, r))
                                              and r[0] <= r[1] + 1 for r in ranges)):
        raise ValueError(f"{path}: metadata data.seed_ranges={ranges!r}: expected a list of [first, last] seed pairs")
    return {f"{path}'s training data ({i})": range(first, last + 1) for i, (first, last) in enumerate(ranges)}


def used_seeds(metadata: Mapping[str, Any], path: Path | str) -> dict[str, range]:
    """The seed ranges a checkpoint records it was trained on (`learned_seeds`) or chosen on (its
    validation seeds, ``rl.validation_seeds``, and its gain's, ``action_gain_selection.seeds``),
    named for `coverage_env.seeds.check_seed_use`; `ValueError` naming `path` for a malformed record."""
    used = learned_seeds(metadata, path)
    rl = metadata.get("rl") if isinstance(metadata.get("rl"), dict) else {}
    for key, pair in (("validation", metadata.get("validation_seeds")), ("validation", rl.get("validation_seeds"))):
        if pair is not None:
            if not (isinstance(pair, list) and len(pair) == 2 and all(map(is_int, pair)) and pair[1] >= 0):
                raise ValueError(f"{path}: metadata validation_seeds={pair!r}: expected [first, count]")
            used[f"{path}'s {key}"] = range(pair[0], pair[0] + pair[1])
    selection = metadata.get("action_gain_selection")
    if isinstance(selection, dict) and "seeds" in selection:
        pair = selection["seeds"]
        if not (isinstance(pair, list) and len(pair) == 2 and all(map(is_int, pair)) and pair[0] <= pair[1]):
            raise ValueError(f"{path}: metadata action_gain_selection.seeds={pair!r}: expected [first, last]")
        used[f"{path}'s gain selection"] = range(pair[0], pair[1] + 1)
    return used


def checkpoint_env_config(metadata: Mapping[str, Any]) -> CoverageConfig:
    """The env config a checkpoint's metadata records (the paper config where it records none)."""
    return CoverageConfig.from_json(metadata["env_config"]) if "env_config" in metadata else CoverageConfig()


def check_env_config(checkpoint: CoverageConfig, data: CoverageConfig, path: Path | str, what: str) -> None:
    """`ValueError` naming every field in which the env config of the checkpoint `path` differs
    from the env config of `what` (e.g. "the data")."""
    ours, theirs = ({**config.to_dict(), **config.to_json()} for config in (checkpoint, data))
    fields = [f"{key} ({ours.get(key)!r} vs {theirs.get(key)!r})" for key in sorted(set(ours) | set(theirs))
              if ours.get(key) != theirs.get(key)]
    if fields:
        raise ValueError(f"the env config of {path} differs from that of {what} in {', '.join(fields)}")


def check_architecture_options(given: Mapping[str, Any], architecture: GNNConfig, path: Path | str) -> None:
    """`ValueError` when an architecture option given on the command line (`given`: field -> value,
    None where not given) differs from the architecture of the checkpoint `path` a run continues."""
    for name, value in given.items():
        have = getattr(architecture, name)
        if value is not None and value != have:
            option = "--" + name.replace("_", "-")
            raise ValueError(f"{option} {value} conflicts with {path}, whose {name} is {have}: a model continued "
                             "from a checkpoint keeps its architecture")
