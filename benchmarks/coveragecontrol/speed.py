"""Our speed beside CoverageControl's, measured in one run on one world.

CoverageControl (``coverage-control==1.3.1``, GPL) stays outside our dependencies: it runs in a
separate Python environment, whose interpreter `measure` is given, through the stand-alone script
`benchmarks/coveragecontrol/timing_inside_coveragecontrol.py`. That environment needs ``pip
install torch==2.13.0 torch_geometric coverage-control==1.3.1``; the empty ``torchvision``
package it imports (and these calls never use) is made here, in a temporary folder put on its
PYTHONPATH.

The world is environment 0 of `CoverageSim` on coverage_env/CoverageControl-v0 after
``reset(seeds=[seed])``: its density raster (CoverageControl's ``WorldIDF`` takes it as is: its
map's first index is x, as ours) and robot positions, and T = 8 steps of random actions of at most
the speed limit, the same for both. Three ratios, CoverageControl's time ÷ ours:

- full step: its ``StepActions`` + ``ComputeVoronoiCells`` ÷ our `CoverageSim.step` with explored
  maps, the decentralized-CVT features and the map observations (``obs_mode="maps"``);
- whole cells: its ``ComputeVoronoiCells`` ÷ our whole `CoverageEnv.step` (PettingZoo) on the same
  world, raster and positions with r = ∞ (the moments of whole Voronoi cells and the graph);
- expert plan: building its ``NearOptimalCVT`` (10 tries × at most 100 Lloyd iterations, a try
  stopping once no site moves by a pixel) ÷ `ExpertPolicy.plan` with the same tries and iterations,
  stopping once no coordinate moves by a pixel (``tolerance`` = the resolution); also given
  without early stopping (every try runs its 100 iterations).
"""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.timing import median_seconds
from coverage_env.config import CoverageConfig
from coverage_env.env import CoverageEnv
from coverage_env.sim import CoverageSim
from policies import ExpertPolicy

#: The script CoverageControl's environment runs; it imports `benchmarks.timing` as ``timing``, from
#: the folder put on its PYTHONPATH.
TIMING_SCRIPT = Path(__file__).with_name("timing_inside_coveragecontrol.py")
TIMING_FOLDER = Path(__file__).resolve().parents[1]
STEPS = 8


@functools.lru_cache(maxsize=4)
def measure(python: str, repeats: int, seed: int = 0) -> dict[str, float | int]:
    """Both sides' timings on the world of `seed` (medians of `repeats`; see the module doc)."""
    config = CoverageConfig.coveragecontrol(obs_mode="maps")
    sim = CoverageSim(config, n_envs=1)
    sim.reset(seeds=[seed])
    density, start = sim.density[0].copy(), sim.positions[0].copy()
    rng = np.random.default_rng(seed)
    actions = rng.normal(size=(STEPS, config.n_robots, 2)) * config.max_speed
    actions *= np.minimum(1.0, config.max_speed / np.linalg.norm(actions, axis=-1, keepdims=True))
    theirs = _coveragecontrol_timings(python, density, start, actions, repeats)

    def full_steps() -> None:
        for action in actions:
            sim.step(action[None])
            sim.features()
            sim.map_observations()

    whole = CoverageConfig(width=config.width, length=config.length, resolution=config.resolution,
                           n_robots=config.n_robots, sensing_radius=math.inf, max_speed=config.max_speed,
                           density=density, max_cycles=10**6)
    env = CoverageEnv(config=whole)
    env.reset(seed=seed, options={"positions": start})
    action_dicts = [{agent: action[i].astype(np.float32) for i, agent in enumerate(env.possible_agents)}
                    for action in actions]

    def whole_steps() -> None:
        for action in action_dicts:
            env.step(action)

    oracle = sim.oracle(0)
    tries, iterations = theirs["parameters"]["lloyd_tries"], theirs["parameters"]["lloyd_iterations"]
    stopping = ExpertPolicy(n_runs=tries, max_iterations=iterations, tolerance=config.resolution)
    exhaustive = ExpertPolicy(n_runs=tries, max_iterations=iterations, tolerance=0.0)
    plan_repeats = max(1, repeats // 2)
    return {
        "step_ms": 1e3 * median_seconds(full_steps, repeats) / STEPS,
        "whole_step_ms": 1e3 * median_seconds(whole_steps, repeats) / STEPS,
        "expert_s": median_seconds(lambda: stopping.plan(oracle, config.n_robots), plan_repeats),
        "expert_exhaustive_s": median_seconds(lambda: exhaustive.plan(oracle, config.n_robots), plan_repeats),
        "lloyd_tries": tries, "lloyd_iterations": iterations,
        **{f"coveragecontrol_{name}": value for name, value in theirs.items() if name != "parameters"},
    }


def _coveragecontrol_timings(python: str, density: np.ndarray, positions: np.ndarray, actions: np.ndarray,
                             repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        world = Path(folder) / "world.npz"
        np.savez(world, density=density.astype(np.float32), positions=positions, actions=actions)
        stub = Path(folder) / "stub" / "torchvision"
        stub.mkdir(parents=True)
        (stub / "__init__.py").touch()
        path = os.pathsep.join(filter(None, [str(stub.parent), str(TIMING_FOLDER), os.environ.get("PYTHONPATH")]))
        done = subprocess.run([python, str(TIMING_SCRIPT), str(world), str(repeats)], capture_output=True,
                              text=True, env={**os.environ, "PYTHONPATH": path}, check=False)
    if done.returncode != 0:
        raise ValueError(f"CoverageControl's timing script failed under {python}:\n{done.stderr.strip()}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def full_step_ratio(repeats: int, python: str) -> tuple[float, str]:
    t = measure(python, repeats)
    return t["coveragecontrol_step_ms"] / t["step_ms"], (
        f"x CoverageControl's StepActions + ComputeVoronoiCells ({t['coveragecontrol_step_ms']:.2f} ms) per full "
        f"step of ours with memory, features and maps ({t['step_ms']:.2f} ms), 1024², N=32 (target >= 20x)")


def whole_cells_ratio(repeats: int, python: str) -> tuple[float, str]:
    t = measure(python, repeats)
    return t["coveragecontrol_voronoi_ms"] / t["whole_step_ms"], (
        f"x CoverageControl's ComputeVoronoiCells ({t['coveragecontrol_voronoi_ms']:.2f} ms) per whole "
        f"CoverageEnv.step of ours at r=inf ({t['whole_step_ms']:.3f} ms), 1024², N=32 (target >= 50x)")


def expert_ratio(repeats: int, python: str) -> tuple[float, str]:
    t = measure(python, repeats)
    return t["coveragecontrol_near_optimal_cvt_s"] / t["expert_s"], (
        f"x CoverageControl's NearOptimalCVT ({t['coveragecontrol_near_optimal_cvt_s']:.2f} s) per expert plan of "
        f"ours, {t['lloyd_tries']} tries x <= {t['lloyd_iterations']} iterations, stop below 1 px ({t['expert_s']:.3f} s; without early stop "
        f"{t['expert_exhaustive_s']:.3f} s, "
        f"{t['coveragecontrol_near_optimal_cvt_s'] / t['expert_exhaustive_s']:.1f}x) (target >= 50x)")
