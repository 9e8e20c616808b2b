"""Checkpoints of `CoverageGNN`: one ``.pt`` file with the weights and JSON metadata.

A checkpoint is a single ``.pt`` file written by `torch.save` holding a plain dict::

    {"state_dict": {name: tensor, ...}, "metadata_json": "<JSON string>"}

so it loads with ``torch.load(path, weights_only=True)`` (tensors and a string only). The JSON
metadata always has ``"format"`` (`CHECKPOINT_FORMAT`), ``"architecture"`` (`GNNConfig.to_dict`),
``"coverage_env_version"`` and ``"torch_version"``, plus whatever the caller passes (by convention
``"env_config"`` — a `CoverageConfig` is stored via its ``to_json`` — and data/training summaries).
`save_checkpoint` also writes a human-readable copy of the metadata next to it (``<stem>.json``);
that sidecar is informational only, `load_checkpoint` reads the ``.pt`` alone.

The metadata also holds ``"weights_sha256"``: a sha256 over every tensor's name, dtype, shape and
bytes, in sorted name order. `save_checkpoint` refuses a model with NaN or inf weights;
`load_checkpoint` refuses (`ValueError`, naming the file) a file torch cannot read, metadata that
is not a JSON object with the keys above of the right types, weights that do not match the
checksum (a corrupted file) and non-finite weights. A checkpoint without a checksum is refused
too; to re-save one, load ``blob = torch.load(path, weights_only=True)``, put
``blob["state_dict"]`` into a ``CoverageGNN(GNNConfig.from_dict(metadata["architecture"]))`` and
`save_checkpoint` it with the metadata minus `RESERVED_METADATA`.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from coverage_env.config import CoverageConfig
from coverage_env.extras import require
from coverage_env.files import atomic_write, jsonable
from policies.gnn.config import GNNConfig
from policies.gnn.model import CoverageGNN

torch = require("torch")

#: Directory `GNNPolicy.pretrained(name)` reads ``{name}.pt`` from (monkeypatch it in tests).
CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"

#: Version tag of the checkpoint layout written by `save_checkpoint`.
CHECKPOINT_FORMAT = "coverage_env.gnn/1"

#: Metadata keys `save_checkpoint` writes itself (a caller's metadata must not hold them).
RESERVED_METADATA = frozenset({"format", "architecture", "coverage_env_version", "torch_version", "weights_sha256"})


#: Metadata key of the weights' checksum (`_weights_sha256`), one of `RESERVED_METADATA`.
_CHECKSUM_KEY = "weights_sha256"
#: Metadata keys every checkpoint holds, with their JSON types.
_METADATA_TYPES = {"architecture": dict, "coverage_env_version": str, "torch_version": str, _CHECKSUM_KEY: str}


def _weights_sha256(state: Mapping[str, torch.Tensor]) -> str:
    """Hex sha256 over every tensor's name, dtype, shape and bytes, in sorted name order."""

    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        digest.update(json.dumps([name, str(tensor.dtype), list(tensor.shape)]).encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def _nonfinite_weights(state: Mapping[str, torch.Tensor]) -> list[str]:
    """``"name (count)"`` for every floating-point tensor of `state` that holds NaN or inf values."""
    counts = {name: int((~torch.isfinite(t)).sum()) for name, t in state.items() if t.is_floating_point()}
    return [f"{name} ({count} values)" for name, count in sorted(counts.items()) if count]


def save_checkpoint(
    path: str | Path, model: CoverageGNN, metadata: Mapping[str, Any] | None = None, sidecar: bool = True
) -> Path:

    """Write `model`'s weights and metadata to the single file `path` (see module doc).

    `metadata` is any JSON-friendly mapping (a `CoverageConfig` value is stored via ``to_json``);
    by convention ``"env_config"`` holds the env config the model was trained for, which
    `load_checkpoint(expected_config=...)` checks. The keys of `RESERVED_METADATA` (format,
    architecture, versions, weights checksum) are written by this function. A model with NaN or
    inf weights raises `ValueError`. With `sidecar`, a readable copy of the metadata goes to
    ``<path stem>.json`` (never read back). Both files are written atomically (`atomic_write`):
    a killed writer leaves the previous files or none, never a part of one.
    """
    import coverage_env

    if not isinstance(model, CoverageGNN):
        raise ValueError(f"model must be a CoverageGNN, got {type(model).__name__}")
    clash = sorted(RESERVED_METADATA & set(metadata or {}))
    if clash:
        raise ValueError(f"metadata keys {clash} are reserved (written by save_checkpoint)")
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    nonfinite = _nonfinite_weights(state)
    if nonfinite:
        raise ValueError(f"refusing to save a model with non-finite weights: {', '.join(nonfinite)}")
    meta = {
        "format": CHECKPOINT_FORMAT,
        "architecture": model.config.to_dict(),
        "coverage_env_version": coverage_env.__version__,
        "torch_version": torch.__version__,
        _CHECKSUM_KEY: _weights_sha256(state),
        **jsonable(dict(metadata or {})),
    }
    text = json.dumps(meta, indent=2, sort_keys=True)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        torch.save({"state_dict": state, "metadata_json": text}, handle)
    if sidecar:
        with atomic_write(path.with_suffix(".json")) as handle:
            handle.write((text + "\n").encode())
    return path


def _config_mismatches(expected: Mapping[str, Any], stored: Mapping[str, Any]) -> list[str]:
    """What differs between the `expected` env config and the `stored` one. The caller completes
    `stored` with `CoverageConfig`'s defaults: a field newer than the checkpoint has its default,
    which keeps the behaviour the model was trained with."""
    problems = []
    for key, want in expected.items():
        if key not in stored:
            problems.append(f"{key}: expected {want!r}, not recorded in the checkpoint")
            continue
        have = stored[key]
        same = have == want
        if not same and isinstance(have, (int, float)) and isinstance(want, (int, float)):
            same = math.isclose(have, want, rel_tol=1e-9, abs_tol=1e-12)
        if not same:
            problems.append(f"{key}: checkpoint has {have!r}, expected {want!r}")
    return problems


def _read_metadata(path: Path, text: Any) -> dict[str, Any]:
    """The metadata dict of the checkpoint `path` from its ``metadata_json``; `ValueError` unless it
    is a JSON object of this `CHECKPOINT_FORMAT` with every key `save_checkpoint` writes."""
    if not isinstance(text, str):
        raise ValueError(f"{path}: 'metadata_json' must be a string, got {type(text).__name__}")
    try:
        metadata = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: 'metadata_json' is not valid JSON: {error}") from error
    if not isinstance(metadata, dict):
        raise ValueError(f"{path}: the metadata must be a JSON object, got {type(metadata).__name__}")
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: unsupported checkpoint format {metadata.get('format')!r}; expected {CHECKPOINT_FORMAT!r}")
    if _CHECKSUM_KEY not in metadata:
        raise ValueError(f"{path}: the metadata has no weights checksum ({_CHECKSUM_KEY!r}); re-save the checkpoint "
                         "as the policies.gnn docstring ('Checkpoint format') describes")
    types = {**_METADATA_TYPES, **({"env_config": dict} if "env_config" in metadata else {})}
    problems = [f"{key!r} missing" for key in types if key not in metadata]
    problems += [f"{key!r} is a {type(metadata[key]).__name__}, expected a {kind.__name__}"
                 for key, kind in types.items() if key in metadata and not isinstance(metadata[key], kind)]
    if problems:
        raise ValueError(f"{path}: invalid metadata: " + "; ".join(problems))
    return metadata


def load_checkpoint(
    path: str | Path, expected_config: Any = None, map_location: Any = "cpu"
) -> tuple[CoverageGNN, dict[str, Any]]:
    """Load a checkpoint of `save_checkpoint` -> (model in eval mode, metadata dict).

    Uses ``torch.load(path, weights_only=True)``. Raises `ValueError` naming `path` when the file
    is not such a checkpoint (unreadable, or its metadata is not a JSON object with the keys and
    types `save_checkpoint` writes), when its weights do not match the stored checksum or hold NaN
    or inf, when its state_dict does not match the stored `GNNConfig` (missing/unexpected keys or
    wrong shapes: checked before any model is built, so a stored architecture larger than the
    file's weights allocates nothing, `_parameter_shapes`), or when `expected_config` (a `CoverageConfig` or a mapping of its fields; only
    the fields given are compared) disagrees with the stored ``"env_config"``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # noqa: BLE001 - re-raised with context
        raise ValueError(f"{path} is not a loadable GNN checkpoint: {error}") from error
    if not isinstance(blob, dict) or "state_dict" not in blob or "metadata_json" not in blob:
        raise ValueError(f"{path} is not a GNN checkpoint (expected keys 'state_dict' and 'metadata_json')")
    metadata = _read_metadata(path, blob["metadata_json"])
    state = blob["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) and torch.is_tensor(v) for k, v in state.items()):
        raise ValueError(f"{path}: 'state_dict' must map parameter names to tensors")
    if _weights_sha256(state) != metadata[_CHECKSUM_KEY]:
        raise ValueError(f"{path}: the weights do not match the checksum in the metadata ({_CHECKSUM_KEY!r}): "
                         "the file is corrupted or was modified outside save_checkpoint")
    nonfinite = _nonfinite_weights(state)
    if nonfinite:
        raise ValueError(f"{path}: non-finite weights: {', '.join(nonfinite)}")
    try:
        config = GNNConfig.from_dict(metadata["architecture"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"{path}: invalid 'architecture' in the metadata: {error}") from error
    reference = _parameter_shapes(path, config, len(state))
    problems = [f"missing {k} {shape}" for k, shape in reference.items() if k not in state]
    problems += [f"unexpected {k} {tuple(v.shape)}" for k, v in state.items() if k not in reference]
    problems += [
        f"{k}: shape {tuple(state[k].shape)} in the file, {shape} for the stored architecture"
        for k, shape in reference.items()
        if k in state and tuple(state[k].shape) != shape
    ]
    if problems:
        raise ValueError(f"{path}: state_dict does not match the stored architecture {config}: " + "; ".join(problems))
    model = CoverageGNN(config)  # its weights are as large as the file's, whose shapes it has
    model.load_state_dict(state)
    model.eval()
    if expected_config is not None:
        if "env_config" not in metadata:
            raise ValueError(f"{path}: an env config was expected but the checkpoint records none ('env_config')")
        expected = jsonable(expected_config)
        if not isinstance(expected, Mapping):
            raise ValueError(f"expected_config must be a CoverageConfig or a mapping, got {type(expected_config).__name__}")
        problems = _config_mismatches(expected, {**CoverageConfig().to_json(), **metadata["env_config"]})
        if problems:
            raise ValueError(f"{path}: env config mismatch: " + "; ".join(problems))
    return model, metadata


def _parameter_shapes(path: Path, config: GNNConfig, tensors: int) -> dict[str, tuple[int, ...]]:
    """The state_dict shapes of a `CoverageGNN` of `config`, from one built on torch's meta device
    (shapes without memory), so a stored architecture larger than its weights costs nothing. The
    modules built one by one (`GNNConfig.layers` graph filters, `GNNConfig.cnn_layers`
    convolutions) each hold tensors of their own, so each count is first bounded by the `tensors`
    the file holds."""
    counts = {"layers": config.layers, **({"cnn_layers": config.cnn_layers} if config.takes_maps else {})}
    for name, count in counts.items():
        if count > tensors:
            raise ValueError(f"{path}: the stored architecture's {name}={count} needs more tensors than the "
                             f"{tensors} of its state_dict")
    with torch.device("meta"):
        model = CoverageGNN(config)
    return {name: tuple(tensor.shape) for name, tensor in model.state_dict().items()}


def available_checkpoints(directory: str | Path | None = None) -> list[str]:
    """Sorted names (file stems) of the ``.pt`` checkpoints in `directory` (default `CHECKPOINT_DIR`)."""
    directory = Path(CHECKPOINT_DIR if directory is None else directory)
    if not directory.is_dir():
        return []
    return sorted(p.stem for p in directory.glob("*.pt"))
