"""`Context`: what every experiment of one run shares, and its cached evaluations."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.evaluate import Evaluation, evaluate
from benchmarks.experiments.modes import Mode
from benchmarks.models import ModelCache, ModelSpec, ResolvedModel
from coverage_env.config import CoverageConfig
from coverage_env.files import write_json_atomic
from policies import ExpertPolicy


class Context:
    """What every experiment of one run shares: sizes, seeds, output folder and the model cache."""

    def __init__(self, mode: Mode, out: Path, models: ModelCache, trials: int, first_seed: int, progress: bool):
        self.mode, self.out, self.models = mode, out, models
        self.trials, self.first_seed, self.progress = trials, first_seed, progress
        self.base = CoverageConfig() if mode.max_cycles is None else CoverageConfig(max_cycles=mode.max_cycles)
        self.seeds = list(range(first_seed, first_seed + trials))

    def spec(self, env: CoverageConfig, k_hops: int = 2) -> ModelSpec:
        """The model of K hops trained in `env`; the paper-config ones may come from the shipped set."""
        shipped = f"paper-k{k_hops}" if _same_config(env, self.base) else None
        return ModelSpec(env=env, k_hops=k_hops, sizes=self.mode.sizes, shipped=shipped)

    def model(self, env: CoverageConfig, k_hops: int = 2) -> ResolvedModel:
        return self.models.resolve(self.spec(env, k_hops))

    def expert(self) -> tuple[ExpertPolicy, str]:
        kwargs = dict(self.mode.expert)
        return ExpertPolicy(**kwargs), "expert:" + json.dumps(kwargs, sort_keys=True)

    def folder(self, experiment: str) -> Path:
        folder = self.out / experiment
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def evaluate(self, folder: Path, name: str, policy: Any, identity: str, config: CoverageConfig,
                 seeds: list[int] | None = None) -> Evaluation:
        """`benchmarks.evaluate.evaluate`, cached as ``folder/evaluations/{name}.json``; the cache
        key holds `identity`, the policy's action gain (if it has one), the config and the seeds."""
        seeds = self.seeds if seeds is None else seeds
        path = folder / "evaluations" / f"{_slug(name)}.json"
        key = json.loads(json.dumps({"policy": identity, "action_gain": getattr(policy, "action_gain", None),
                                     "config": config.to_json(), "seeds": seeds}))
        if path.exists():
            try:
                stored = json.loads(path.read_text())
            except json.JSONDecodeError:
                stored = {}
            if stored.get("key") == key:
                return Evaluation(np.asarray(stored["seeds"], dtype=np.int64), np.asarray(stored["rewards"], float),
                                  np.asarray(stored["peaks"], float))
        result = evaluate(policy, config, seeds, progress=name if self.progress else False)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, {"key": key, **result.to_json()}, indent=None)
        return result


def _same_config(a: CoverageConfig, b: CoverageConfig) -> bool:
    return json.dumps(a.to_json(), sort_keys=True) == json.dumps(b.to_json(), sort_keys=True)


def _slug(name: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in name.replace("=", ""))
    return "_".join(part for part in keep.split("_") if part)
