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
``maps``         (E, T, N, C, S, S)  map observations, float16 (configs with
                 f16                 ``obs_mode="maps"`` only)
===============  ==================  ===============================================

A dataset generated with ``sample_every=k`` (manifest field ``sample_every``) holds every k-th
state, t = 0, k, 2k, .. < T: its second axis has len(range(0, T, k)) entries. Shards with maps are
written compressed (`numpy.savez_compressed`).

The expert is `policies.ExpertPolicy` (best-of-M + Hungarian, the default) or, with
``expert={"policy": "ClairvoyantCVT"}``, `policies.ClairvoyantCVT`, the labeler of
CoverageControl's task (LPAC imitates it); the other keys of `expert` are `ExpertPolicy`'s
keyword arguments (`make_expert`).

GNNs with ``area_offsets=True`` also take p - g, which is not stored: `with_area_offsets` derives it
from the positions.

Episode e of the dataset uses seed ``first_seed + e``; shard k holds episodes
[k·shard_size, (k+1)·shard_size). Files are written to a temporary name and renamed, so a shard
either exists whole or not at all; the manifest is rewritten (atomically) after every shard. An
interrupted run, rerun with the same arguments, skips the shards the manifest lists and makes the
others, so nothing is lost or duplicated.

Every writer of a folder (`generate`, `save_aggregate`, and `python -m imitation train/dagger` for
the folder of their checkpoint) holds its `writer_lock` for the whole run, so a second writer is
refused instead of mixing its files with the first one's, and the temporaries of killed writers
are deleted when the next writer opens the folder.

Loading (`load`) trusts nothing in the manifest it can check: it refuses, with a `DatasetError`
naming the folder, shard and field, a damaged shard (checksum), a shard file named outside the
folder, arrays whose shapes disagree with the manifest's config (``n_robots``, ``max_cycles``) or
episode counts, a manifest whose episode total disagrees with its shards or with the episodes it
was asked for (an unfinished generation), the same folder given twice, folders with different
configs or experts, and seeds in more than one shard (an episode must not be both trained and validated on).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from tqdm.auto import tqdm

import coverage_env
from coverage_env.cli import nonnegative_int, positive_int
from coverage_env.config import CoverageConfig, check_fields, is_int
from coverage_env.files import atomic_write, sha256_file, write_json_atomic, writer_lock
from coverage_env.seeds import TRAINING
from coverage_env.sim import MAP_CHANNELS, CoverageSim
from policies.expert import N_RUNS
from policies.rollout import rollout as batched_rollout

MANIFEST = "manifest.json"
ARRAYS = ("features", "adjacency", "positions", "actions", "seeds")
#: The array shards hold in addition for configs with ``obs_mode="maps"``.
MAPS = "maps"
#: The experts `make_expert` builds, by ``expert["policy"]``.
EXPERTS = ("ExpertPolicy", "ClairvoyantCVT")


@dataclass(frozen=True)
class GenerateConfig:
    """The settings of ``python -m imitation generate``, each an option of it (``--shard-size``, ...)."""

    shard_size: int = field(default=50, metadata={"type": positive_int})
    """Episodes per shard (the unit a resumed run skips or redoes)."""
    first_seed: int = field(default=TRAINING.first, metadata={"type": nonnegative_int})
    """Seed of the first episode; episode k uses first_seed + k."""
    workers: int | None = field(default=None, metadata={"type": positive_int})
    """Local processes (None: all cores)."""
    expert: str = field(default="ExpertPolicy", metadata={"choices": EXPERTS})
    """The labeler: ExpertPolicy (best-of-M + Hungarian) or ClairvoyantCVT (CoverageControl's
    clairvoyant, which LPAC imitates)."""
    expert_runs: int = field(default=N_RUNS, metadata={"type": positive_int})
    """M, the random starts of ExpertPolicy."""
    sample_every: int = field(default=1, metadata={"type": positive_int})
    """Keep every k-th state (1: all)."""

    def __post_init__(self) -> None:
        positive = (lambda v: is_int(v) and v >= 1, "must be an integer >= 1")
        check_fields(self, {
            "shard_size": positive, "expert_runs": positive, "sample_every": positive,
            "first_seed": (lambda v: is_int(v) and v >= 0, "must be an integer >= 0"),
            "workers": (lambda v: v is None or (is_int(v) and v >= 1), "must be None or an integer >= 1"),
            "expert": (lambda v: v in EXPERTS, f"must be one of {EXPERTS}"),
        })

    def expert_record(self) -> dict[str, Any]:
        """The ``expert`` settings `generate` takes (`make_expert`)."""
        return {"n_runs": self.expert_runs} if self.expert == "ExpertPolicy" else {"policy": self.expert}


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


def make_expert(expert: dict | None = None) -> Any:
    """The expert a dataset's ``expert`` settings name (see the module doc); `ValueError` for an
    unknown ``"policy"``."""
    from policies import ClairvoyantCVT, ExpertPolicy

    settings = dict(expert or {})
    name = settings.pop("policy", "ExpertPolicy")
    if name not in EXPERTS:
        raise ValueError(f"unknown expert policy {name!r}; known: {list(EXPERTS)}")
    if name == "ClairvoyantCVT":
        if settings:
            raise ValueError(f"ClairvoyantCVT takes no settings, got {sorted(settings)}")
        return ClairvoyantCVT()
    return ExpertPolicy(**settings)


def expert_settings(expert: dict | None = None) -> dict:
    """The settings of the expert `make_expert` builds from `expert`, complete: ``"policy"`` and
    every keyword argument of that policy with its default filled in, so that two datasets labelled
    by the same expert record equal settings however they were written; `ValueError` as
    `make_expert`."""
    import inspect

    labeler = make_expert(expert)
    settings = {name: parameter.default for name, parameter in inspect.signature(type(labeler)).parameters.items()
                if parameter.default is not inspect.Parameter.empty}
    given = {key: value for key, value in (expert or {}).items() if key != "policy"}
    return {"policy": type(labeler).__name__, **settings, **given}


def rollout(
    config: CoverageConfig,
    seeds: Sequence[int],
    labeler: Any,
    driver: Any | None = None,
    sample_every: int = 1,
) -> dict[str, np.ndarray]:
    """Run one episode per seed in a batched sim and record states and `labeler`'s actions: the
    arrays of a shard (see the module docstring), from `policies.rollout.rollout`, every
    `sample_every`-th state; with the maps of a config with ``obs_mode="maps"``.

    The robots are driven by `driver` (default: the labeler itself, i.e. expert rollouts); with a
    learned `driver` this is DAgger's data collection: the states the learner visits, labelled by
    the expert. Both follow the policy protocol (`reset_batch`, `act_batch`).
    """
    states = ("features", "adjacency", "positions") + ((MAPS,) if config.obs_mode == "maps" else ())
    arrays = batched_rollout(labeler if driver is None else driver, config, seeds, labeler=labeler,
                             record=states + ("actions",), every=sample_every)
    labelled = arrays["actions"].shape[1]  # the states before the last step, each with its label
    out = {name: arrays[name][:, :labelled].copy() for name in states}
    out["positions"] = out["positions"].astype(np.float32)
    return {**out, "actions": arrays["actions"], "seeds": arrays["seeds"]}


def write_shard(folder: Path, spec: ShardSpec, arrays: dict[str, np.ndarray]) -> str:
    """Write a shard atomically (compressed when it holds maps); returns its sha256."""
    path = folder / spec.filename
    save = np.savez_compressed if MAPS in arrays else np.savez
    with atomic_write(path) as handle:
        save(handle, **arrays)
    return sha256_file(path)


def _generate_shard(folder: str, config_json: dict, spec: ShardSpec, expert_json: dict,
                    sample_every: int) -> tuple[int, str]:
    """Worker: roll out the expert for one shard and write it (runs in a subprocess or on Ray)."""
    config = CoverageConfig.from_json(config_json)
    arrays = rollout(config, spec.seeds, make_expert(expert_json), sample_every=sample_every)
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
    sample_every: int = 1,
) -> dict:
    """Generate (or finish) an expert dataset in `folder`, holding its `writer_lock`; returns the
    manifest.

    Args:
        expert: the expert's settings (`make_expert`; default: `ExpertPolicy` with its defaults).
        workers: local processes (default: all cores); 1 runs in this process.
        use_ray / ray_address: run the shards as Ray tasks instead (`ray.init(address=...)`;
            None starts a local Ray instance). The data is identical to the local backend's.
        sample_every: keep every `sample_every`-th state of each episode (see the module doc).
    """
    folder = Path(folder)
    expert = dict(expert or {})
    make_expert(expert)  # unknown settings fail here, before any file is written
    if not (is_int(sample_every) and sample_every >= 1):
        raise ValueError(f"sample_every={sample_every!r}: must be an integer >= 1")
    specs = shard_specs(n_episodes, shard_size, first_seed)
    with writer_lock(folder):
        manifest = _open_manifest(folder, config, shard_size, first_seed, expert, n_episodes, sample_every)
        done = {int(k) for k, entry in manifest["shards"].items() if entry.get("seeds") == _seed_range(specs, int(k))}
        todo = [spec for spec in specs if spec.index not in done]
        bar = tqdm(total=n_episodes, initial=n_episodes - sum(len(s.seeds) for s in todo), desc="expert episodes",
                   unit="ep", disable=not progress)

        def record(index: int, digest: str) -> None:
            spec = specs[index]
            manifest["shards"][str(index)] = {
                "file": spec.filename, "episodes": len(spec.seeds), "seeds": _seed_range(specs, index),
                "sha256": digest,
            }
            manifest["episodes"] = sum(entry["episodes"] for entry in manifest["shards"].values())
            write_json_atomic(folder / MANIFEST, manifest)
            bar.update(len(spec.seeds))

        jobs = [(str(folder), config.to_json(), spec, expert, sample_every) for spec in todo]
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
    folder: Path, config: CoverageConfig, shard_size: int, first_seed: int, expert: dict, n_episodes: int,
    sample_every: int,
) -> dict:
    """The manifest of a generation in `folder`: the existing one (same settings required), less the
    shards whose files are missing or damaged, or a new one; written back before returning."""
    settings = {
        "config": config.to_json(),
        "shard_size": shard_size,
        "first_seed": first_seed,
        "expert": expert,
        **({"sample_every": sample_every} if sample_every != 1 else {}),
    }
    path = folder / MANIFEST
    if path.exists():
        manifest = read_manifest(folder)
        for key, value in settings.items():
            if manifest.get(key) != json.loads(json.dumps(value)):
                raise DatasetError(f"{path}: existing dataset has {key}={manifest.get(key)!r}, asked for {value!r}")
        for index, entry in list(manifest["shards"].items()):
            shard = folder / entry["file"]
            if not shard.exists() or sha256_file(shard) != entry["sha256"]:
                del manifest["shards"][index]
        manifest["episodes"] = sum(entry["episodes"] for entry in manifest["shards"].values())
    else:
        manifest = {**settings, "shards": {}, "episodes": 0, "version": coverage_env.__version__}
    manifest["requested_episodes"] = max(n_episodes, manifest.get("requested_episodes", 0))
    manifest["arrays"] = _arrays_of(config)
    write_json_atomic(path, manifest)
    return manifest


def read_manifest(folder: Path | str) -> dict:
    """The manifest of dataset folder `folder`, checked field by field: a valid ``config``, whole
    ``episodes`` and ``requested_episodes``, and shard entries each naming its own file inside the
    folder (``shard-<index>.npz``), a count of episodes >= 1, a seed range [first, stop) that can
    hold them and a sha256. Raises `DatasetError` naming the folder and field otherwise."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{folder} has no {MANIFEST}: not a dataset folder")
    try:
        manifest = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as error:
        raise DatasetError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path} holds a {type(manifest).__name__}, not a manifest object")
    for key, kind in (("config", dict), ("shards", dict), ("episodes", int), ("requested_episodes", int)):
        if not isinstance(manifest.get(key), kind) or isinstance(manifest.get(key), bool):
            raise DatasetError(f"{path}: field {key} is {manifest.get(key)!r}, expected a {kind.__name__}")
    try:
        CoverageConfig.from_json(manifest["config"])
    except (ValueError, TypeError) as error:
        raise DatasetError(f"{path}: field config is not a valid CoverageConfig: {error}") from None
    every = manifest.get("sample_every", 1)
    if not (is_int(every) and every >= 1):
        raise DatasetError(f"{path}: field sample_every is {every!r}, expected an integer >= 1")
    for index, entry in manifest["shards"].items():
        _check_shard_entry(path, index, entry)
    return manifest


def _check_shard_entry(path: Path, index: str, entry: Any) -> None:
    where = f"{path}: shard {index!r}"
    if not index.isdigit() or not isinstance(entry, dict):
        raise DatasetError(f"{where} is not a numbered shard entry")
    expected = ShardSpec(int(index), ()).filename
    if entry.get("file") != expected:
        raise DatasetError(f"{where} names file {entry.get('file')!r}; it must be {expected!r} in {path.parent}")
    episodes, seeds = entry.get("episodes"), entry.get("seeds")
    if not is_int(episodes) or episodes < 1:
        raise DatasetError(f"{where}: field episodes is {episodes!r}, expected an integer >= 1")
    if not (isinstance(seeds, list) and len(seeds) == 2 and all(map(is_int, seeds))
            and seeds[1] - seeds[0] >= episodes):
        raise DatasetError(f"{where}: field seeds is {seeds!r}, expected [first, stop) holding its {episodes} episodes")
    if not isinstance(entry.get("sha256"), str):
        raise DatasetError(f"{where}: field sha256 is {entry.get('sha256')!r}, expected a hex digest")


def read_manifests(folders: Path | str | Iterable[Path | str]) -> list[dict]:
    """The manifests (`read_manifest`) of the dataset folders to be used together, cross-checked:
    no folder given twice, one env config, one expert (`expert_settings`) and one sampling
    (``sample_every``) for all, and no seed in two shards of any of them.
    Raises `DatasetError` naming the folders (and the differing config fields) otherwise."""
    folders = _folder_list(folders)
    if not folders:
        raise DatasetError("no dataset folders given")
    seen: dict[Path, Path] = {}
    for folder in folders:
        if folder.resolve() in seen:
            raise DatasetError(f"dataset folder {folder} is given twice (also as {seen[folder.resolve()]}): "
                               "its episodes would be used twice")
        seen[folder.resolve()] = folder
    manifests = [read_manifest(folder) for folder in folders]
    first = manifests[0]["config"]
    for folder, manifest in zip(folders[1:], manifests[1:]):
        other = manifest["config"]
        fields = [f"{key} ({first.get(key)!r} vs {other.get(key)!r})"
                  for key in sorted(set(first) | set(other)) if first.get(key) != other.get(key)]
        if fields:
            raise DatasetError(f"dataset configs differ: {folders[0]} and {folder} differ in {', '.join(fields)}")
    every = {manifest.get("sample_every", 1) for manifest in manifests}
    if len(every) > 1:
        raise DatasetError(f"datasets {list(map(str, folders))} keep different shares of their states (sample_every "
                           f"{sorted(every)}): their episodes have different lengths")
    experts = [expert_settings(manifest.get("expert")) for manifest in manifests]
    for folder, expert in zip(folders[1:], experts[1:]):
        fields = [f"{key} ({experts[0].get(key)!r} vs {expert.get(key)!r})"
                  for key in sorted(set(experts[0]) | set(expert)) if experts[0].get(key) != expert.get(key)]
        if fields:
            raise DatasetError(f"dataset experts differ: {folders[0]} and {folder} were labelled by experts that "
                               f"differ in {', '.join(fields)}")
    ranges = sorted(((*entry["seeds"], folder, index) for folder, manifest in zip(folders, manifests)
                     for index, entry in manifest["shards"].items()), key=lambda shard: shard[:2])
    furthest = None
    for start, stop, folder, index in ranges:
        if furthest is not None and start < furthest[0]:
            raise DatasetError(f"seeds {start}..{min(stop, furthest[0]) - 1} are in shard {index} of {folder} and in "
                               f"shard {furthest[2]} of {furthest[1]}: an episode must not be used twice (it could be "
                               "trained and validated on); use folders generated with disjoint --first-seed ranges")
        if furthest is None or stop > furthest[0]:
            furthest = (stop, folder, index)
    return manifests


def _folder_list(folders: Path | str | Iterable[Path | str]) -> list[Path]:
    return [Path(folders)] if isinstance(folders, (str, Path)) else [Path(folder) for folder in folders]


def load(folders: Path | str | Iterable[Path | str]) -> dict[str, np.ndarray]:
    """All shards of one or more dataset folders, concatenated along episodes (written into arrays
    allocated once, so that loading needs no second copy of the data).

    Checks the manifests (`read_manifests`), that each folder holds every episode its manifest
    declares and was asked for, and every shard: its checksum, and its arrays' dtypes and shapes against
    the manifest's config (``n_robots``, ``max_cycles``), its episode count and seed range.
    Raises `DatasetError` naming the folder, shard and field of the first disagreement.
    """
    folders = _folder_list(folders)
    manifests = read_manifests(folders)
    names = _arrays_of(CoverageConfig.from_json(manifests[0]["config"]))
    for folder, manifest in zip(folders, manifests):
        held = sum(entry["episodes"] for entry in manifest["shards"].values())
        if held != manifest["episodes"]:
            raise DatasetError(f"{folder / MANIFEST}: field episodes is {manifest['episodes']} but its shards hold "
                               f"{held} episodes: the manifest was edited or damaged")
        if held < manifest["requested_episodes"]:
            raise DatasetError(f"{folder} holds {held} of the {manifest['requested_episodes']} episodes of its "
                               "requested_episodes: its generation did not finish; rerun it with the same arguments")
    total = sum(manifest["episodes"] for manifest in manifests)
    if total == 0:
        raise DatasetError(f"no finished shards in {list(map(str, folders))}")
    out: dict[str, np.ndarray] = {}
    filled = 0
    for folder, manifest in zip(folders, manifests):
        config = CoverageConfig.from_json(manifest["config"])
        for index in sorted(manifest["shards"], key=int):
            arrays = _read_shard(folder, manifest["shards"][index], config, manifest.get("sample_every", 1))
            count = len(arrays["seeds"])
            for name in names:
                if name not in out:
                    out[name] = np.empty((total,) + arrays[name].shape[1:], arrays[name].dtype)
                out[name][filled : filled + count] = arrays[name]
            filled += count
    return out


def _arrays_of(config: CoverageConfig) -> list[str]:
    """The arrays of a shard of `config`'s dataset."""
    return list(ARRAYS) + ([MAPS] if config.obs_mode == "maps" else [])


def _read_shard(folder: Path, entry: dict, config: CoverageConfig, sample_every: int) -> dict[str, np.ndarray]:
    """The arrays of the shard `entry` describes, checked against it, `config` and `sample_every`."""
    shard = folder / entry["file"]
    if not shard.exists():
        raise DatasetError(f"{shard} is listed in the manifest but missing")
    if sha256_file(shard) != entry["sha256"]:
        raise DatasetError(f"{shard} is damaged: its sha256 does not match the manifest; "
                           "delete it and rerun generation")
    e, t, n = entry["episodes"], len(range(0, config.max_cycles, sample_every)), config.n_robots
    expected = {"features": ((e, t, n, 3), np.float32), "adjacency": ((e, t, n, n), np.bool_),
                "positions": ((e, t, n, 2), np.float32), "actions": ((e, t, n, 2), np.float32),
                "seeds": ((e,), np.int64)}
    if config.obs_mode == "maps":
        size = config.obs_map_size
        expected[MAPS] = ((e, t, n, MAP_CHANNELS, size, size), np.float16)
    with np.load(shard, allow_pickle=False) as data:
        missing = sorted(set(expected) - set(data.files))
        if missing:
            raise DatasetError(f"{shard} lacks the arrays {missing}")
        arrays = {name: data[name] for name in expected}
    for name, (shape, dtype) in expected.items():
        if arrays[name].shape != shape or arrays[name].dtype != dtype:
            raise DatasetError(f"{shard}: array {name} is {arrays[name].dtype} {arrays[name].shape}, expected "
                               f"{np.dtype(dtype)} {shape} from the manifest's episodes={e}, config.max_cycles="
                               f"{config.max_cycles}, sample_every={sample_every}, config.n_robots={n}")
    start, stop = entry["seeds"]
    seeds = arrays["seeds"]
    if len(np.unique(seeds)) != e or seeds.min() < start or seeds.max() >= stop:
        raise DatasetError(f"{shard}: its seeds {seeds.min()}..{seeds.max()} ({len(np.unique(seeds))} distinct) "
                           f"are not {e} distinct seeds in the manifest's seeds range [{start}, {stop})")
    return arrays


def with_area_offsets(data: dict[str, np.ndarray], config: CoverageConfig) -> dict[str, np.ndarray]:
    """`data` and ``"area_offsets"`` (E, T, N, 2) f32: p - g at every stored state, as the
    deployed policy reads it (`coverage_env.sim.CoverageSim.area_offsets`, the config's sensor),
    for training GNNs with ``area_offsets=True``; `config` is the env config the data was
    generated with."""
    offsets = CoverageSim(config).area_offsets(data["positions"])
    return {**data, "area_offsets": offsets}


def save_aggregate(folder: Path | str, arrays: dict[str, np.ndarray], config: CoverageConfig, expert: dict,
                   sample_every: int = 1, note: dict | None = None) -> dict:
    """Write already-collected episodes (e.g. one DAgger round, every `sample_every`-th state,
    labelled by the expert of settings `expert`) as a one-shard dataset, holding the folder's
    `writer_lock`; `note` (e.g. the DAgger round) goes into the manifest's ``"note"``."""
    spec = ShardSpec(0, tuple(int(s) for s in arrays["seeds"]))
    seeds = [int(arrays["seeds"].min()), int(arrays["seeds"].max()) + 1]
    with writer_lock(folder) as folder:
        digest = write_shard(folder, spec, arrays)
        manifest = {
            "config": config.to_json(), "shard_size": len(spec.seeds), "first_seed": int(spec.seeds[0]),
            "expert": dict(expert), **({"note": note} if note else {}),
            "shards": {"0": {"file": spec.filename, "episodes": len(spec.seeds), "seeds": seeds, "sha256": digest}},
            "episodes": len(spec.seeds), "requested_episodes": len(spec.seeds), "arrays": _arrays_of(config),
            "version": coverage_env.__version__, **({"sample_every": sample_every} if sample_every != 1 else {}),
        }
        write_json_atomic(folder / MANIFEST, manifest)
    return manifest
