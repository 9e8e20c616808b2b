"""The controllers of `python -m benchmarks coveragecontrol`, their runs on a test set, and the
stored results that ``--merge`` and ``--transfer-only`` read (checked by `read_result`)."""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.coveragecontrol.report import PUBLISHED, summarize, write_outputs
from benchmarks.coveragecontrol.test_set import prepare_test_set, raster_sha256
from benchmarks.coveragecontrol.transfer import TRANSFER
from coverage_env.config import CoverageConfig
from coverage_env.sim import CoverageSim
from policies import CentralizedCVT, ClairvoyantCVT, DecentralizedCVT, Policy

CONTROLLERS = {"ClairvoyantCVT": ClairvoyantCVT, "CentralizedCVT": CentralizedCVT, "DecentralizedCVT": DecentralizedCVT}


def controller_label(name_or_path: str) -> str:
    """A controller's label in every output: its name, or a checkpoint path's file stem."""
    return Path(name_or_path).stem if name_or_path.endswith(".pt") else name_or_path


def make_controller(name_or_path: str) -> Policy:
    """A new controller: a CVT of `CONTROLLERS` or a shipped GNN by name, or the GNN of a ``.pt``
    checkpoint by its path."""
    if name_or_path in CONTROLLERS:
        return CONTROLLERS[name_or_path]()
    from policies.gnn import GNNPolicy

    if name_or_path.endswith(".pt"):
        return GNNPolicy.from_checkpoint(name_or_path)
    return GNNPolicy.pretrained(name_or_path)


def check_labels(models: Sequence[str]) -> None:
    """`ValueError` unless the `models` have labels of their own (`controller_label`), none a CVT's."""
    labels: dict[str, list[str]] = {}
    for model in [*CONTROLLERS, *models]:
        labels.setdefault(controller_label(model), []).append(model)
    clashes = [f"{label} ({', '.join(sources)})" for label, sources in labels.items() if len(sources) > 1]
    if clashes:
        raise ValueError(f"controllers must have distinct labels; these share one: {'; '.join(clashes)}")


def run_controller(name: str, policy: Policy, config: CoverageConfig, worlds: dict[str, np.ndarray], batch: int,
                   progress: bool) -> np.ndarray:
    """(W, T + 1) CoverageControl costs of controller `policy` (labelled `name`) on every world
    (t = 0 .. T), `batch` worlds stepped together."""
    from tqdm import tqdm

    count, steps = len(worlds["seeds"]), config.max_cycles
    costs = np.zeros((count, steps + 1))
    bar = tqdm(total=count * steps, desc=name, unit="env-step", disable=not progress, leave=False)
    for begin in range(0, count, batch):
        chunk = slice(begin, min(count, begin + batch))
        seeds = [int(s) for s in worlds["seeds"][chunk]]
        sim = CoverageSim(config, n_envs=len(seeds))
        sim.reset(seeds=seeds, positions=worlds["positions"][chunk])
        for b, expected in enumerate(worlds["raster_sha256"][chunk]):
            if raster_sha256(sim.density[b]) != expected:
                raise ValueError(f"world of seed {seeds[b]} does not regenerate to its manifest's raster sha256")
        scale = 1.0 / (sim.density.reshape(len(seeds), -1).max(-1) * sim.domain.resolution**2)  # M.sum(), M.max() = 1
        policy.reset_batch(sim)
        costs[chunk, 0] = -sim.reward * scale
        for t in range(steps):
            sim.step(policy.act_batch(sim))
            costs[chunk, t + 1] = -sim.reward * scale
            bar.update(len(seeds))
    bar.close()
    return costs


def result_of(path: Path, config: CoverageConfig) -> dict[str, Any] | None:
    """The result in `path` (a ``results.json``, checked by `read_result`) if there is one and it
    is of `config`, else None."""
    if not path.exists():
        return None
    result = read_result(path)
    return result if CoverageConfig.from_json(result["config"]) == config else None


def evaluate(args: argparse.Namespace, config: CoverageConfig, seeds: list[int], out: Path, test_set: Path,
             previous: dict[str, Any] | None = None, case: str | None = None) -> dict[str, Any]:
    """Run the controllers `args` asks for (``--controllers``, ``--models``; beside those of
    `previous`, the earlier result in `out` that ``--merge`` keeps, see `mergeable_result`) with
    `config` on the worlds of `seeds` from the test set in folder `test_set` (`prepare_test_set`),
    and write the result into `out` (`write_outputs`); returns it. `case`: the transfer case, None
    for the main evaluation."""
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    worlds = prepare_test_set(test_set, config, seeds)
    test_set_sha256 = json.loads((test_set / "manifest.json").read_text())["worlds_sha256"]
    if previous is not None and previous["test_set_sha256"] != test_set_sha256:
        raise ValueError(f"--merge: {out / 'results.json'} is of another evaluation: test set sha256 "
                         f"{previous['test_set_sha256'][:16]}… there, {test_set_sha256[:16]}… here; run without "
                         "--merge or into another --out")
    kept = {} if previous is None else previous["costs"]
    asked = {name: name for name in ["ClairvoyantCVT", *args.controllers] if name not in kept}
    asked |= {controller_label(model): model for model in args.models}
    made = {name: (source, make_controller(source)) for name, source in asked.items()}  # a refusal comes before any run
    costs, seconds, models = {}, {}, {}
    for name, (source, policy) in made.items():
        begin = time.perf_counter()
        costs[name] = run_controller(name, policy, config, worlds, args.batch, not args.no_progress)
        seconds[name] = time.perf_counter() - begin
        if source not in CONTROLLERS:
            models[name] = {"source": source, "weights_sha256": policy.metadata["weights_sha256"],
                            "action_gain": policy.action_gain}
    reused = [name for name in kept if name not in costs]
    for name in reused:
        costs[name] = np.array(kept[name])
        seconds[name] = previous["summary"][name]["seconds"]
        if name in previous.get("models", {}):
            models[name] = previous["models"][name]
    order = list(dict.fromkeys(["ClairvoyantCVT", *kept, *asked]))
    costs = {name: costs[name] for name in order}
    published = PUBLISHED if case is None else {}
    results = {"task": "coverage_env/CoverageControl-v0", "params": args.params, "case": case,
               "changes": TRANSFER[case] if case is not None else {}, "config": config.to_json(), "seeds": seeds,
               "worlds": len(seeds), "steps": config.max_cycles, "test_set": str(test_set),
               "test_set_sha256": test_set_sha256, "summary": summarize(costs, seconds, published),
               "models": {name: models[name] for name in order if name in models}, "reused": reused,
               "published": published, "seconds": time.perf_counter() - started,
               "costs": {name: cost.tolist() for name, cost in costs.items()}}
    write_outputs(results, costs, out)
    return results


def mergeable_result(path: Path, config: CoverageConfig, seeds: list[int]) -> dict[str, Any] | None:
    """The earlier result in `path` (a ``results.json``, checked by `read_result`) that ``--merge``
    keeps controllers of, or None if there is none; `ValueError` saying what differs unless it was
    made with `config` and `seeds` (`evaluate` compares its test set's sha256 once it has the test
    set)."""
    if not path.exists():
        return None
    previous = read_result(path)
    theirs, ours = CoverageConfig.from_json(previous["config"]).to_json(), config.to_json()
    fields = [f"{key} {theirs.get(key, 'default')} there, {ours.get(key, 'default')} here"
              for key in dict.fromkeys([*theirs, *ours]) if theirs.get(key) != ours.get(key)]
    problems = [f"config ({'; '.join(fields)})"] if fields else []
    if previous["seeds"] != seeds:
        problems.append(f"seeds {previous['seeds'][0]}.. ({len(previous['seeds'])} worlds) there, "
                        f"{seeds[0]}.. ({len(seeds)}) here")
    if problems:
        raise ValueError(f"--merge: {path} is of another evaluation: {'; '.join(problems)}; run without --merge "
                         "or into another --out")
    return previous


#: The keys of a result (``results.json``), as `evaluate` writes them.
RESULT_KEYS = ("task", "params", "case", "changes", "config", "seeds", "worlds", "steps", "test_set",
               "test_set_sha256", "summary", "models", "reused", "published", "seconds", "costs")


def read_result(path: Path) -> dict[str, Any]:
    """The result in `path` (a ``results.json``), checked: `RESULT_KEYS`; a valid config; distinct
    integer seeds, as many as ``worlds``; ``steps`` the config's; per controller (the clairvoyant
    among them) finite costs of shape (worlds, steps + 1); the provenance of every learned one;
    a summary equal to the one its costs give (`summarize`). `ValueError` naming the field
    otherwise."""
    def refuse(problem: str) -> None:
        raise ValueError(f"{path} is not a result this command writes: {problem}; rerun without --merge "
                         "or into another --out")

    try:
        result = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        refuse(f"not JSON ({error})")
    if not isinstance(result, dict):
        refuse(f"a JSON {type(result).__name__}, not an object")
    missing = [key for key in RESULT_KEYS if key not in result]
    if missing:
        refuse(f"it lacks the key(s) {', '.join(missing)}")
    try:
        config = CoverageConfig.from_json(result["config"])
    except (ValueError, TypeError, KeyError, AttributeError) as error:
        refuse(f"its config is not a CoverageConfig ({error})")
    seeds = result["seeds"]
    if (not isinstance(seeds, list) or not seeds or not all(type(seed) is int and seed >= 0 for seed in seeds)
            or len(set(seeds)) != len(seeds)):
        refuse("seeds must be a non-empty list of distinct integers >= 0")
    if result["worlds"] != len(seeds) or result["steps"] != config.max_cycles:
        refuse(f"worlds {result['worlds']!r} and steps {result['steps']!r} must be the {len(seeds)} seeds and the "
               f"config's max_cycles {config.max_cycles}")
    costs = result["costs"]
    if not isinstance(costs, dict) or "ClairvoyantCVT" not in costs:
        refuse("costs must map each controller to its costs, ClairvoyantCVT (the normalizer) among them")
    shape = (len(seeds), config.max_cycles + 1)
    arrays = {}
    for name, values in costs.items():
        try:
            arrays[name] = np.array(values, dtype=np.float64)
        except (ValueError, TypeError):
            refuse(f"costs[{name!r}] is not an array of numbers")
        if arrays[name].shape != shape:
            refuse(f"costs[{name!r}] has shape {arrays[name].shape}, not {shape} (worlds, steps + 1)")
        if not np.isfinite(arrays[name]).all():
            refuse(f"costs[{name!r}] holds NaN or infinite values")
    models, summary, published = result["models"], result["summary"], result["published"]
    learned = [name for name in costs if name not in CONTROLLERS]
    if not isinstance(models, dict) or sorted(models) != sorted(learned) or not all(
            isinstance(model, dict) and isinstance(model.get("source"), str)
            and isinstance(model.get("weights_sha256"), str) and _finite(model.get("action_gain"))
            for model in models.values()):
        refuse(f"models must give the source, weights_sha256 and action_gain of exactly the learned controllers "
               f"{learned}")
    if not isinstance(summary, dict) or list(summary) != list(costs) or not all(
            isinstance(row, dict) and _finite(row.get("seconds")) for row in summary.values()):
        refuse("summary must have a row, with its seconds, for each controller of costs, in their order")
    if not isinstance(published, dict) or not all(_finite(value) for value in published.values()):
        refuse("published must map controllers to numbers")
    expected = summarize(arrays, {name: row["seconds"] for name, row in summary.items()}, published)
    for name, row in expected.items():
        differs = [key for key, value in row.items() if not _same(summary[name].get(key, "missing"), value)]
        if differs:
            refuse(f"summary[{name!r}] disagrees with its costs in {', '.join(differs)}")
    return result


def _finite(value: Any) -> bool:
    """Whether `value` is a finite real number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _same(stored: Any, computed: Any) -> bool:
    """Whether a stored summary value is the computed one (None as None, numbers to 1e-9)."""
    if computed is None or stored is None:
        return stored is computed
    return _finite(stored) and math.isclose(stored, computed, rel_tol=1e-9, abs_tol=1e-12)
