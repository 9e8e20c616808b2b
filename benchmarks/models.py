"""The GNN models the paper experiments use: shipped checkpoints, or trained and cached.

A model is described by a `ModelSpec`: the environment it is trained in (a `CoverageConfig`),
its number of hops K and the `TrainingSizes` of its expert dataset and behaviour cloning.
`resolve(spec, cache)` returns a `ResolvedModel`:

1. if ``spec.shipped`` names a shipped checkpoint (``GNNPolicy.pretrained(name)``, e.g.
   "paper-k2") whose recorded ``env_config`` equals ``spec.env`` and whose K is ``spec.k_hops``,
   that checkpoint is used (unless the cache was built with ``use_shipped=False``);
2. otherwise the model cache folder is searched for ``{tag}-{key}.pt``, where ``key`` is a hash
   of everything that determines the model (env config, architecture, dataset and training
   settings), and the model is loaded from there;
3. otherwise an expert dataset is generated into ``{cache}/data/{tag}-{datakey}/``
   (`imitation.dataset.generate`, resumable) and a model is fitted to it (`imitation.train.train_bc`)
   and saved to the cache (`policies.gnn.save_checkpoint`, which writes atomically),
   so an interrupted run picks up where it stopped.

Models of the same env config and dataset settings share one dataset (e.g. K = 0, 1 and 2).
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import policies.gnn as gnn
from coverage_env.config import CoverageConfig
from coverage_env.files import sha256_file, sha256_json, write_json_atomic
from imitation.dataset import generate, load, read_manifests
from imitation.provenance import checkpoint_metadata, data_record
from imitation.train import TrainConfig, train_bc
from policies.expert import N_RUNS
from policies.gnn import GNNConfig, GNNPolicy, save_checkpoint


@dataclass(frozen=True)
class TrainingSizes:
    """How a model that is not shipped is made: expert dataset and behaviour-cloning settings."""

    episodes: int = 2000
    """Expert episodes in the training dataset (seeds ``first_seed`` ...)."""
    first_seed: int = 0
    """Seed of the first training episode (keep the range apart from the evaluation seeds)."""
    shard_size: int = 50
    """Episodes per dataset shard (the unit of resumption)."""
    expert_runs: int = N_RUNS
    """M, random restarts of the clairvoyant expert."""
    expert_iterations: int | None = None
    """Lloyd iterations per expert restart (None: `ExpertPolicy`'s default)."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Behaviour-cloning settings (default: `TrainConfig`'s)."""
    workers: int | None = None
    """Processes generating the dataset (None: all cores)."""

    def expert(self) -> dict[str, Any]:
        """Keyword arguments of `ExpertPolicy` for data generation."""
        kwargs: dict[str, Any] = {"n_runs": self.expert_runs}
        if self.expert_iterations is not None:
            kwargs["max_iterations"] = self.expert_iterations
        return kwargs

@dataclass(frozen=True)
class ModelSpec:
    """One GNN model: where it is trained, its K, and how it is made if not shipped."""

    env: CoverageConfig
    k_hops: int = 2
    sizes: TrainingSizes = field(default_factory=TrainingSizes)
    shipped: str | None = None
    """Name of a shipped checkpoint to use instead, if it matches `env` and `k_hops`."""

    @property
    def tag(self) -> str:
        """Readable prefix of the cache file names, e.g. ``N10-r2-K2``."""
        return f"N{self.env.n_robots}-r{self.env.sensing_radius:g}-K{self.k_hops}"

    def architecture(self) -> GNNConfig:
        return GNNConfig(k_hops=self.k_hops)

    def data_fields(self) -> dict[str, Any]:
        """Everything that determines the expert dataset."""
        sizes = self.sizes
        return {
            "env": self.env.to_json(),
            "episodes": sizes.episodes,
            "first_seed": sizes.first_seed,
            "shard_size": sizes.shard_size,
            "expert": sizes.expert(),
        }

    def key_fields(self) -> dict[str, Any]:
        """Everything that determines the trained model (the cache key is a hash of this)."""
        return {
            "data": self.data_fields(),
            "architecture": self.architecture().to_dict(),
            "training": dataclasses.asdict(self.sizes.train),
        }

    @property
    def key(self) -> str:
        return sha256_json(self.key_fields())[:12]

    @property
    def data_key(self) -> str:
        return sha256_json(self.data_fields())[:12]


@dataclass
class ResolvedModel:
    """A usable model and where it came from."""

    spec: ModelSpec
    policy: GNNPolicy
    source: str
    """"shipped", "cache" or "trained"."""
    path: Path
    identity: str
    """A string that changes whenever the weights do (for caching evaluations)."""
    note: str = ""

    def policy_copy(self, communication: bool = True, action_gain: float | None = None) -> GNNPolicy:
        """A fresh policy around the same weights (e.g. with communication ablated), with the
        model's own action gain unless `action_gain` is given (`GNNPolicy.copy`)."""
        return self.policy.copy(communication=communication, action_gain=action_gain)

    def describe(self) -> dict[str, Any]:
        training = (self.policy.metadata or {}).get("training", {})
        data = (self.policy.metadata or {}).get("data", {})
        return {
            "tag": self.spec.tag, "k_hops": self.spec.k_hops, "source": self.source, "path": str(self.path),
            "identity": self.identity, "note": self.note,
            "train_episodes": data.get("episodes"), "epochs": training.get("epochs"),
            "best_val_loss": training.get("best_val_loss"), "lr": training.get("lr"),
        }


class ModelCache:
    """Resolves `ModelSpec`s to models (see the module docstring), remembering them per run."""

    def __init__(self, folder: Path | str, use_shipped: bool = True, progress: bool = True,
                 shipped_dir: Path | str | None = None) -> None:
        self.folder = Path(folder)
        self.use_shipped = use_shipped
        self.progress = progress
        self.shipped_dir = None if shipped_dir is None else Path(shipped_dir)
        """Where the shipped checkpoints are (None: `policies.gnn.checkpoint.CHECKPOINT_DIR`, read at use)."""
        self._resolved: dict[str, ResolvedModel] = {}

    def resolve(self, spec: ModelSpec) -> ResolvedModel:
        """The model of `spec`: shipped, cached or trained now (see the module docstring)."""
        memo = f"{spec.shipped}|{spec.key}"
        if memo not in self._resolved:
            self._resolved[memo] = self._resolve(spec)
        return self._resolved[memo]

    def resolved(self) -> list[dict[str, Any]]:
        """Descriptions of every model resolved so far."""
        return [model.describe() for model in self._resolved.values()]

    # ------------------------------------------------------------------ internals
    def _resolve(self, spec: ModelSpec) -> ResolvedModel:
        note = ""
        if spec.shipped is not None:
            if self.use_shipped:
                shipped, note = self.shipped(spec)
                if shipped is not None:
                    return shipped
            else:
                note = f"shipped {spec.shipped!r} not used (use_shipped=False)"
            print(f"[models] {spec.tag}: {note}; using a model trained through imitation", flush=True)
        path = self.folder / f"{spec.tag}-{spec.key}.pt"
        if path.exists():
            try:
                policy = GNNPolicy.from_checkpoint(path)
            except ValueError as error:
                print(f"[models] {path} is unreadable ({error}); training it again", flush=True)
            else:
                if (policy.metadata or {}).get("cache_key") == spec.key:
                    return ResolvedModel(spec, policy, "cache", path, f"{spec.tag}-{spec.key}", note)
                print(f"[models] {path} has another cache key; training it again", flush=True)
        policy = self._train(spec, path)
        return ResolvedModel(spec, policy, "trained", path, f"{spec.tag}-{spec.key}", note)

    def shipped(self, spec: ModelSpec) -> tuple[ResolvedModel | None, str]:
        """`GNNPolicy.pretrained(spec.shipped)` if it exists and was trained in `spec.env` with K hops."""
        name = spec.shipped
        try:
            policy = GNNPolicy.pretrained(name, directory=self.shipped_dir, expected_config=spec.env)
        except ValueError as error:
            return None, f"shipped checkpoint {name!r} not usable here ({error})"
        if policy.model.config.k_hops != spec.k_hops:
            return None, f"shipped checkpoint {name!r} has K={policy.model.config.k_hops}, expected K={spec.k_hops}"
        path = Path(gnn.checkpoint.CHECKPOINT_DIR if self.shipped_dir is None else self.shipped_dir) / f"{name}.pt"
        identity = f"shipped:{name}:{sha256_file(path)[:12]}"
        return ResolvedModel(spec, policy, "shipped", path, identity, f"shipped checkpoint {name!r}"), ""

    def _dataset(self, spec: ModelSpec) -> Path:
        folder = self.folder / "data" / f"N{spec.env.n_robots}-r{spec.env.sensing_radius:g}-{spec.data_key}"
        sizes = spec.sizes
        manifest = folder / "manifest.json"
        if manifest.exists() and json.loads(manifest.read_text()).get("episodes") == sizes.episodes:
            return folder
        print(f"[models] {spec.tag}: generating {sizes.episodes} expert episodes into {folder}", flush=True)
        folder.mkdir(parents=True, exist_ok=True)
        write_json_atomic(folder / "spec.json", spec.data_fields())
        generate(folder, spec.env, sizes.episodes, shard_size=sizes.shard_size, first_seed=sizes.first_seed,
                 expert=sizes.expert(), workers=sizes.workers, progress=self.progress)
        return folder

    def _train(self, spec: ModelSpec, path: Path) -> GNNPolicy:
        folder = self._dataset(spec)
        data = load(folder)
        train = spec.sizes.train
        print(f"[models] {spec.tag}: behaviour cloning, {train.epochs} epochs on {len(data['seeds'])} episodes",
              flush=True)
        result = train_bc(data, spec.architecture(), train, log_csv=path.with_suffix(".log.csv"),
                          progress=self.progress, env_config=spec.env)
        command = "python -m benchmarks " + shlex.join(sys.argv[1:]) if sys.argv else "benchmarks.models"
        metadata = checkpoint_metadata(spec.env, data_record([folder], read_manifests([folder])), result, train,
                                       command, {"action_gain": 1.0, "edge_radius": None},
                                       {"cache_key": spec.key, "cache_key_fields": spec.key_fields()})
        save_checkpoint(path, result.model, metadata)
        policy = GNNPolicy(result.model)
        policy.metadata = json.loads(path.with_suffix(".json").read_text())
        print(f"[models] {spec.tag}: best validation loss {result.best_val_loss:.4f}; wrote {path}", flush=True)
        return policy

