"""Expert datasets: sharded, checksummed, resumable, generated locally or on Ray.

A dataset is a folder::

    manifest.json         config, shard size, seeds, counts, sha256 of every finished shard
    shard-00000.npz       episodes [0, shard_size)  (numpy .npz, no pickles)
    shard-00001.npz       ...

Each shard holds, for E episodes of T steps and N robots, the states the controller saw and the
expert's labels:

===============  ==================  ===============================================
array            shape               meaning
===============  ==================  ===============================================
``features``     (E, T, N, 3) f32    node features [p - c(r), m(r)] (the observation)
``adjacency``    (E, T, N, N) bool   Voronoi-neighbour graph
``positions``    (E, T, N, 2) f32    robot positions (edge weights are derived from them)
``actions``      (E, T, N, 2) f32    the expert's action in that state (the label)
``seeds``        (E,) int64          episode seeds
===============  ==================  ===============================================

GNNs with ``area_offsets=True`` also take p - g, which is not stored: `with_area_offsets` derives it
from the positions.

Episode e of the dataset uses seed ``first_seed + e``; shard k holds episodes
[k·shard_size, (k+1)·shard_size). Files are written to a temporary name and renamed, so a shard
either exists whole or not at all; the manifest is rewritten (atomically) after every shard. An
interrupted run, rerun with the same arguments, skips the shards the manifest lists and makes the
others, so nothing is lost or duplicated. Loading checks every shard's checksum and refuses a
damaged one with an error naming it.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from tqdm.auto import tqdm

import coverage_env
from coverage_env.config import CoverageConfig
from coverage_env.domain import Domain
from coverage_env.sim import CoverageSim, area_offsets

MANIFEST = "manifest.json"
ARRAYS = ("features", "adjacency", "positions", "actions", "seeds")


class DatasetError(ValueError):
    """A dataset folder is inconsistent, damaged or made with other settings."""


@dataclass(frozen=True)
class ShardSpec:
    """What one shard holds: its index and the seeds of its episodes."""

    index: int
    seeds: tuple[int, ...]

    @property
    def filename(self) -> str:
        return f"shard-{self.index:05d}.npz"


def shard_specs(n_episodes: int, shard_size: int, first_seed: int) -> list[ShardSpec]:
    """The shards of a dataset of `n_episodes` episodes with seeds from `first_seed`."""
    if n_episodes < 1 or shard_size < 1:
        raise ValueError(f"n_episodes={n_episodes} and shard_size={shard_size} must both be >= 1")
    return [
        ShardSpec(k, tuple(range(first_seed + start, first_seed + min(start + shard_size, n_episodes))))
        for k, start in enumerate(range(0, n_episodes, shard_size))
    ]


def rollout(
    config: CoverageConfig,
    seeds: Sequence[int],
    labeler: Any,
    driver: Any | None = None,
) -> dict[str, np.ndarray]:
    """Run one episode per seed in a batched sim and record states and `labeler`'s actions.

    The robots are driven by `driver` (default: the labeler itself, i.e. expert rollouts); with a
    learned `driver` this is DAgger's data collection: the states the learner visits, labelled by
    the expert. Both follow the policy protocol (`reset_batch`, `act_batch`).
    """
    sim = CoverageSim(config, n_envs=len(seeds))
    sim.reset(seeds=list(seeds))
    labeler.reset_batch(sim)
    if driver is not None:
        driver.reset_batch(sim)
    e, t, n = len(seeds), config.max_cycles, config.n_robots
    record = {
        "features": np.empty((e, t, n, 3), np.float32),
        "adjacency": np.empty((e, t, n, n), np.bool_),
        "positions": np.empty((e, t, n, 2), np.float32),
        "actions": np.empty((e, t, n, 2), np.float32),
        "seeds": np.asarray(seeds, dtype=np.int64),
    }
    for step in range(t):
        record["features"][:, step] = sim.features()
        record["adjacency"][:, step] = sim.moments.adjacency
        record["positions"][:, step] = sim.positions
        labels = labeler.act_batch(sim)
        record["actions"][:, step] = labels
        sim.step(labels if driver is None else driver.act_batch(sim))
    return record


def write_shard(folder: Path, spec: ShardSpec, arrays: dict[str, np.ndarray]) -> str:
    """Write a shard atomically; returns its sha256."""
    path = folder / spec.filename
    temporary = path.with_name(path.name + f".tmp-{os.getpid()}")
    with open(temporary, "wb") as handle:
        np.savez(handle, **arrays)
        handle.flush()
        os.fsync(handle.fileno())
    digest = sha256(temporary)
    os.replace(temporary, path)
    return digest


def sha256(path: Path) -> str:
    hasher = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            hasher.update(block)
    return hasher.hexdigest()


def write_json_atomic(path: Path, data: Any) -> None:
    temporary = path.with_name(path.name + f".tmp-{os.getpid()}")
    temporary.write_text(json.dumps(data, indent=2))
    os.replace(temporary, path)


def _generate_shard(folder: str, config_json: dict, spec: ShardSpec, expert_json: dict) -> tuple[int, str]:
    """Worker: roll out the expert for one shard and write it (runs in a subprocess or on Ray)."""
    from policies import ExpertPolicy

    config = CoverageConfig.from_json(config_json)
    arrays = rollout(config, spec.seeds, ExpertPolicy(**expert_json))
    return spec.index, write_shard(Path(folder), spec, arrays)


def generate(
    folder: Path | str,
    config: CoverageConfig,
    n_episodes: int,
    shard_size: int = 50,
    first_seed: int = 0,
    expert: dict | None = None,
    workers: int | None = None,
    ray_address: str | None = None,
    use_ray: bool = False,
    progress: bool = True,
) -> dict:
    """Generate (or finish) an expert dataset in `folder`; returns the manifest.

    Args:
        expert: keyword arguments of `ExpertPolicy` (default: its defaults).
        workers: local processes (default: all cores); 1 runs in this process.
        use_ray / ray_address: run the shards as Ray tasks instead (`ray.init(address=...)`;
            None starts a local Ray instance). The data is identical to the local backend's.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    expert = dict(expert or {})
    specs = shard_specs(n_episodes, shard_size, first_seed)
    manifest = _open_manifest(folder, config, shard_size, first_seed, expert, n_episodes)
    done = {int(k) for k, entry in manifest["shards"].items() if entry.get("seeds") == _seed_range(specs, int(k))}
    todo = [spec for spec in specs if spec.index not in done]
    bar = tqdm(total=n_episodes, initial=n_episodes - sum(len(s.seeds) for s in todo), desc="expert episodes",
               unit="ep", disable=not progress)

    def record(index: int, digest: str) -> None:
        spec = specs[index]
        manifest["shards"][str(index)] = {
            "file": spec.filename, "episodes": len(spec.seeds), "seeds": _seed_range(specs, index), "sha256": digest,
        }
        manifest["episodes"] = sum(entry["episodes"] for entry in manifest["shards"].values())
        write_json_atomic(folder / MANIFEST, manifest)
        bar.update(len(spec.seeds))

    jobs = [(str(folder), config.to_json(), spec, expert) for spec in todo]
    if use_ray or ray_address is not None:
        _run_on_ray(jobs, ray_address, record)
    else:
        _run_locally(jobs, workers, record)
    bar.close()
    return manifest


def _seed_range(specs: list[ShardSpec], index: int) -> list[int] | None:
    """[first, last + 1) of shard `index`'s seeds, or None when the dataset has no such shard."""
    if index >= len(specs):
        return None
    return [specs[index].seeds[0], specs[index].seeds[-1] + 1]


def _run_locally(jobs: list[tuple], workers: int | None, record: Callable[[int, str], None]) -> None:
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            record(*_generate_shard(*job))
        return
    import multiprocessing

    # Each worker runs its kernels on one thread: the processes already fill the cores.
    with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_single_threaded) as pool:
        for index, digest in pool.imap_unordered(_star_generate, jobs):
            record(index, digest)


def _single_threaded() -> None:
    import numba

    numba.set_num_threads(1)


def _star_generate(job: tuple) -> tuple[int, str]:
    return _generate_shard(*job)


def _run_on_ray(jobs: list[tuple], address: str | None, record: Callable[[int, str], None]) -> None:
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(_generate_shard)
        pending = [remote.remote(*job) for job in jobs]
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            record(*ray.get(finished[0]))
    finally:
        if started_here:
            ray.shutdown()


def _open_manifest(
    folder: Path, config: CoverageConfig, shard_size: int, first_seed: int, expert: dict, n_episodes: int
) -> dict:
    settings = {
        "config": config.to_json(),
        "shard_size": shard_size,
        "first_seed": first_seed,
        "expert": expert,
    }
    path = folder / MANIFEST
    if path.exists():
        manifest = json.loads(path.read_text())
        for key, value in settings.items():
            if manifest.get(key) != json.loads(json.dumps(value)):
                raise DatasetError(f"{path}: existing dataset has {key}={manifest.get(key)!r}, asked for {value!r}")
        for index, entry in list(manifest["shards"].items()):
            shard = folder / entry["file"]
            if not shard.exists() or sha256(shard) != entry["sha256"]:
                del manifest["shards"][index]
    else:
        manifest = {**settings, "shards": {}, "episodes": 0, "version": coverage_env.__version__}
    manifest["requested_episodes"] = max(n_episodes, manifest.get("requested_episodes", 0))
    manifest["arrays"] = list(ARRAYS)
    write_json_atomic(path, manifest)
    return manifest


def load(folders: Path | str | Iterable[Path | str]) -> dict[str, np.ndarray]:
    """All shards of one or more dataset folders, concatenated along episodes.

    Raises `DatasetError` naming the file when a shard is missing or fails its checksum.
    """
    if isinstance(folders, (str, Path)):
        folders = [folders]
    parts: dict[str, list[np.ndarray]] = {name: [] for name in ARRAYS}
    for folder in map(Path, folders):
        path = folder / MANIFEST
        if not path.exists():
            raise DatasetError(f"{folder} has no {MANIFEST}: not a dataset folder")
        manifest = json.loads(path.read_text())
        for index in sorted(manifest["shards"], key=int):
            entry = manifest["shards"][index]
            shard = folder / entry["file"]
            if not shard.exists():
                raise DatasetError(f"{shard} is listed in the manifest but missing")
            if sha256(shard) != entry["sha256"]:
                raise DatasetError(f"{shard} is damaged: its sha256 does not match the manifest; delete it and rerun generation")
            with np.load(shard, allow_pickle=False) as data:
                for name in ARRAYS:
                    parts[name].append(data[name])
    if not parts["seeds"]:
        raise DatasetError(f"no finished shards in {list(map(str, folders))}")
    return {name: np.concatenate(arrays) for name, arrays in parts.items()}


def with_area_offsets(data: dict[str, np.ndarray], config: CoverageConfig) -> dict[str, np.ndarray]:
    """`data` and ``"area_offsets"`` (E, T, N, 2) f32: p - g at every stored state (see
    `coverage_env.sim.area_offsets`), for training GNNs with ``area_offsets=True``; `config` is the
    env config the data was generated with."""
    offsets = area_offsets(data["positions"], Domain.from_config(config), config.sensing_radius)
    return {**data, "area_offsets": offsets}


def save_aggregate(folder: Path | str, arrays: dict[str, np.ndarray], config: CoverageConfig, note: dict) -> dict:
    """Write already-collected episodes (e.g. one DAgger round) as a one-shard dataset."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    spec = ShardSpec(0, tuple(int(s) for s in arrays["seeds"]))
    digest = write_shard(folder, spec, arrays)
    seeds = [int(arrays["seeds"].min()), int(arrays["seeds"].max()) + 1]
    manifest = {
        "config": config.to_json(), "shard_size": len(spec.seeds), "first_seed": int(spec.seeds[0]),
        "expert": note, "shards": {"0": {"file": spec.filename, "episodes": len(spec.seeds), "seeds": seeds, "sha256": digest}},
        "episodes": len(spec.seeds), "requested_episodes": len(spec.seeds), "arrays": list(ARRAYS),
        "version": coverage_env.__version__,
    }
    write_json_atomic(folder / MANIFEST, manifest)
    return manifest
