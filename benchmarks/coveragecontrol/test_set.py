"""The saved test sets of `python -m benchmarks coveragecontrol`: generated from their seeds,
written atomically, and verified against the worlds their seeds regenerate when read."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coverage_env.config import CoverageConfig
from coverage_env.files import atomic_write, sha256_file, write_json_atomic, writer_lock
from coverage_env.seeds import LARGE_TEST
from coverage_env.sim import CoverageSim

#: First seed of the CoverageControl test worlds (a range of its own, outside every range of
#: `coverage_env.seeds`: 5,000,000 .. 5,000,099 for the default 100 worlds).
FIRST_TEST_SEED = LARGE_TEST.first


def raster_sha256(density: np.ndarray) -> str:
    """sha256 of a density raster as contiguous float64 bytes."""
    return hashlib.sha256(np.ascontiguousarray(density, dtype=np.float64).tobytes()).hexdigest()


#: The arrays of ``worlds.npz``, one entry per world.
WORLD_ARRAYS = ("seeds", "means", "sigmas", "weights", "positions")


def generate_worlds(config: CoverageConfig, seeds: Sequence[int]) -> tuple[dict[str, np.ndarray], list[str]]:
    """The arrays of ``worlds.npz`` (`WORLD_ARRAYS`) for the worlds of `seeds`, and each world's
    `raster_sha256`."""
    sim = CoverageSim(config)
    arrays: dict[str, list] = {name: [] for name in WORLD_ARRAYS}
    hashes = []
    for seed in seeds:
        sim.reset(seeds=[seed])
        for name, value in (("seeds", seed), ("means", sim.means[0]), ("sigmas", sim.sigmas[0]),
                            ("weights", sim.weights[0]), ("positions", sim.positions[0])):
            arrays[name].append(np.array(value))
        hashes.append(raster_sha256(sim.density[0]))
    return {name: np.stack(values) for name, values in arrays.items()}, hashes


def write_test_set(folder: Path, config: CoverageConfig, seeds: Sequence[int]) -> dict[str, Any]:
    """Generate the worlds of `seeds` and save them with their manifest (see the module doc), each
    file atomically, the manifest last."""
    folder.mkdir(parents=True, exist_ok=True)
    arrays, hashes = generate_worlds(config, seeds)
    with atomic_write(folder / "worlds.npz") as handle:
        np.savez(handle, **arrays)
    manifest = {"task": "coverage_env/CoverageControl-v0", "config": config.to_json(), "seeds": [int(s) for s in seeds],
                "worlds_sha256": sha256_file(folder / "worlds.npz"), "raster_sha256": hashes,
                "raster": "float64 density raster (nx, ny), C order, Σ φ h² = 1"}
    write_json_atomic(folder / "manifest.json", manifest)
    return manifest


def load_test_set(folder: Path, config: CoverageConfig, seeds: Sequence[int]) -> dict[str, np.ndarray]:
    """The worlds of a saved test set, after checking its manifest against `config` and `seeds`,
    the checksum of ``worlds.npz``, and every world against the one its seed regenerates (its
    raster's sha256, its mixture and its start positions, exactly); `ValueError` otherwise."""
    manifest = json.loads((folder / "manifest.json").read_text())
    if CoverageConfig.from_json(manifest["config"]) != config:
        raise ValueError(f"test set {folder} was made for another config")
    if manifest["seeds"] != [int(s) for s in seeds]:
        raise ValueError(f"test set {folder} holds seeds {manifest['seeds'][0]}.. ({len(manifest['seeds'])} worlds), "
                         f"not {seeds[0]}.. ({len(seeds)})")
    if sha256_file(folder / "worlds.npz") != manifest["worlds_sha256"]:
        raise ValueError(f"{folder / 'worlds.npz'} does not match its sha256 in manifest.json")
    with np.load(folder / "worlds.npz") as data:
        worlds = {name: data[name] for name in data.files}
    if sorted(worlds) != sorted(WORLD_ARRAYS):
        raise ValueError(f"{folder / 'worlds.npz'} holds the arrays {sorted(worlds)}, not {sorted(WORLD_ARRAYS)}")
    regenerated, hashes = generate_worlds(config, seeds)
    for index, seed in enumerate(seeds):
        differs = [name for name in WORLD_ARRAYS
                   if not np.array_equal(worlds[name][index:index + 1], regenerated[name][index:index + 1])]
        if manifest["raster_sha256"][index:index + 1] != hashes[index:index + 1]:
            differs.append("raster_sha256 (manifest.json)")
        if differs:
            raise ValueError(f"test set {folder}: world {index} (seed {seed}) does not regenerate: its "
                             f"{', '.join(differs)} differ from the regenerated world's")
    worlds["raster_sha256"] = np.array(manifest["raster_sha256"])
    return worlds


def prepare_test_set(folder: Path, config: CoverageConfig, seeds: Sequence[int]) -> dict[str, np.ndarray]:
    """The worlds of `seeds` for `config` from the test set in `folder`: written if missing (under
    the folder's writer lock), then read and verified (`load_test_set`). One test set serves every episode length: its manifest
    holds `config` with the task's 600 steps."""
    generation = config.replace(max_cycles=CoverageConfig.coveragecontrol().max_cycles)
    if not (folder / "manifest.json").exists():
        with writer_lock(folder):
            if not (folder / "manifest.json").exists():
                write_test_set(folder, generation, seeds)
    return load_test_set(folder, generation, seeds)
