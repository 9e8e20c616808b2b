"""Files every command writes: atomic replacement, the writer lock of an output folder, JSON of
our values, and content hashes.

A writer never leaves a half-written file under its final name: `atomic_write` writes to
``<name>.tmp-<pid>`` beside it, syncs it and renames it into place. A writer holds its output
folder's `writer_lock`, which also removes the temporaries (`TEMPORARY`) killed writers left.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import math
import os
import re
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO, Iterator

import numpy as np

#: Names of the temporaries `atomic_write` renames into place (``<name>.tmp-<pid>[.<suffix>]``).
TEMPORARY = re.compile(r".+\.tmp-\d+(\.\w+)?")

#: The lock file `writer_lock` holds in a folder.
LOCK = ".lock"


class FolderInUse(RuntimeError):
    """Another writer holds a folder's `writer_lock`."""


@contextmanager
def writer_lock(folder: Path | str) -> Iterator[Path]:
    """Make `folder` (with its parents) and hold its exclusive writer lock for the block.

    The lock is an `fcntl.flock` on ``folder/.lock``, which records the holder's pid; the OS drops
    it when the holder exits, killed or not, so it never outlives a crash. Once it holds the lock,
    the writer deletes the temporaries (`TEMPORARY`) in `folder`: every writer takes the lock, so
    they are leftovers of killed ones. Another holder, in this process (flock locks belong to the
    open file) or another, makes it raise `FolderInUse` naming the folder and that holder's pid.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise FolderInUse(f"{folder} is in use: another writer (pid {holder}) holds its lock {folder / LOCK}; "
                              "wait for it to finish or choose another output folder") from None
        handle.truncate(0)
        handle.write(str(os.getpid()))
        handle.flush()
        for stale in folder.iterdir():
            if TEMPORARY.fullmatch(stale.name) and stale.is_file():
                stale.unlink()
        yield folder


def temporary_path(path: Path) -> Path:
    """The temporary name `atomic_write` uses for `path`."""
    path = Path(path)
    return path.with_name(f"{path.name}.tmp-{os.getpid()}")


@contextmanager
def atomic_write(path: Path | str) -> Iterator[BinaryIO]:
    """Open a temporary file for writing bytes; on a clean exit it is synced and renamed to `path`,
    on an error removed."""
    path = Path(path)
    temporary = temporary_path(path)
    try:
        with open(temporary, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def write_json_atomic(path: Path | str, data: Any, indent: int | None = 2) -> None:
    """Write `jsonable(data)` to `path` atomically."""
    with atomic_write(path) as handle:
        handle.write((json.dumps(jsonable(data), indent=indent) + "\n").encode())


def jsonable(value: Any) -> Any:
    """JSON-friendly form of our values: objects with ``to_json()``, dataclasses, mappings,
    sequences, numpy arrays and scalars, torch tensors, paths; infinities as the strings "inf"
    and "-inf" (NaN stays a float, which `json` writes as NaN). Anything else is a `TypeError`
    naming its type."""
    if hasattr(value, "to_json") and callable(value.to_json):
        return jsonable(value.to_json())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return jsonable({field.name: getattr(value, field.name) for field in dataclasses.fields(value)})
    if isinstance(value, Mapping):
        return {str(key): jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    if isinstance(value, np.ndarray) or (type(value).__module__ == "torch" and hasattr(value, "tolist")):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"a value of type {type(value).__name__} is not JSON-serializable: {value!r}")


def sha256_file(path: Path | str) -> str:
    """Hex sha256 of a file's bytes."""
    hasher = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            hasher.update(block)
    return hasher.hexdigest()


def sha256_json(value: Any) -> str:
    """Hex sha256 of `jsonable(value)` written with sorted keys (a key for caches)."""
    return hashlib.sha256(json.dumps(jsonable(value), sort_keys=True).encode()).hexdigest()
