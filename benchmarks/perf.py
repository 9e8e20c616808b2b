"""`python -m benchmarks perf`: the performance figures of docs/performance.md, as medians.

Each figure is the median of several repeats, measured in one run on this machine. The targets
are printed beside them; nothing here asserts (timings are not tests).
"""

from __future__ import annotations

import argparse
import functools
import math
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import numba
import numpy as np

from benchmarks.coveragecontrol import speed as coveragecontrol_speed
from benchmarks.swarm import swarm_config
from benchmarks.timing import median_seconds
from coverage_env.cli import output_folder
from coverage_env.config import CoverageConfig
from coverage_env.density import GaussianMixture, row_tables
from coverage_env.domain import Domain
from coverage_env.env import CoverageEnv
from coverage_env.geometry import cell_moments
from coverage_env.sim import CoverageSim
from policies import ExpertPolicy


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (median reported)")
    parser.add_argument("--only", nargs="*", default=None, help="names of the figures to run (all when not given)")
    parser.add_argument("--coveragecontrol-python", default=None, metavar="PYTHON",
                        help="the Python of an environment with coverage-control==1.3.1: adds the figures "
                             f"{', '.join(REFERENCE_FIGURES)} (benchmarks/coveragecontrol/speed.py)")
    parser.add_argument("--out", type=output_folder, default=Path("results/perf"),
                        help=f"folder for the files the figures {', '.join(FILE_FIGURES)} write (table and plot)")


def env_steps_per_second(repeats: int) -> tuple[float, str]:
    env = CoverageEnv()
    actions = {agent: np.array([0.3, -0.2], dtype=np.float32) for agent in env.possible_agents}
    steps = 5 * env.config.max_cycles

    def episodes() -> None:
        for seed in range(5):
            env.reset(seed=seed)
            while env.agents:
                env.step(actions)

    return steps / median_seconds(episodes, repeats), "steps/s (target >= 5,000)"


def sim_robot_steps_per_second(repeats: int) -> tuple[float, str]:
    sim = CoverageSim(n_envs=256)
    sim.reset(seeds=list(range(256)))
    actions = np.random.default_rng(0).normal(size=(256, 10, 2))

    def steps() -> None:
        for _ in range(16):
            sim.step(actions)

    return 16 * 256 * 10 / median_seconds(steps, repeats), "robot-steps/s, B=256 N=10 (target >= 200,000)"


def _big_raster(seed: int = 0) -> tuple[Domain, np.ndarray, np.random.Generator]:
    domain = Domain.rectangle(1024, 1024, 1.0)
    rng = np.random.default_rng(seed)
    mixture = GaussianMixture.random(domain, 32, (30.0, 100.0), rng)
    return domain, row_tables(mixture.rasterize(domain), domain)[None], rng


def kernel_1024_ms(repeats: int) -> tuple[float, str]:
    domain, tables, rng = _big_raster()
    positions = domain.sample(rng, 32)

    def call() -> None:
        for _ in range(100):
            cell_moments(positions, tables, domain.origin, 1.0, np.inf)

    return 1e3 * median_seconds(call, repeats) / 100, "ms per call, 1024x1024 raster, N=32, r=inf (target <= 0.3)"


def expert_plan_ms(repeats: int) -> tuple[float, str]:
    sim = CoverageSim(n_envs=1)
    expert = ExpertPolicy()
    seeds = iter(range(10**6))

    def plan() -> None:
        sim.reset(seeds=[next(seeds)])
        expert.reset_batch(sim)

    return 1e3 * median_seconds(plan, repeats), "ms per episode, paper config, M=16 (target <= 50)"


def expert_1024_seconds(repeats: int) -> tuple[float, str]:
    domain, tables, rng = _big_raster(1)
    config = CoverageConfig(domain=Domain.rectangle(1024, 1024, 1.0), resolution=1.0, n_robots=32)
    sim = CoverageSim(config, n_envs=1)
    sim.tables[0] = tables[0]
    expert = ExpertPolicy(n_runs=10, max_iterations=100, tolerance=0.0)

    def plan() -> None:
        expert.plan(sim.oracle(0), 32)

    return median_seconds(plan, repeats), "s, 1024x1024, N=32, 32 Gaussians, 10 tries x 100 iterations (target <= 0.25)"


def data_generation_episodes_per_second(repeats: int) -> tuple[float, str]:
    import tempfile

    from imitation.dataset import generate

    episodes = 600  # enough that starting the worker processes (a few seconds) is amortized

    def run() -> None:
        with tempfile.TemporaryDirectory() as folder:
            generate(folder, CoverageConfig(), episodes, shard_size=50, progress=False)

    seconds = median_seconds(run, max(1, repeats // 2))
    return episodes / seconds, f"expert episodes/s, paper config, {episodes} episodes, all cores (target >= 20)"


@functools.cache
def _bc_data() -> dict[str, np.ndarray]:
    """100 expert episodes, rolled out once for both BC figures."""
    from imitation.dataset import rollout

    return rollout(CoverageConfig(), list(range(100)), ExpertPolicy(n_runs=2, max_iterations=10))


def _bc_samples_per_second(repeats: int, batch_size: int, device: str = "cpu") -> float:
    """Median training throughput over `repeats` epochs (after one warm-up epoch) on 100 expert
    episodes, training on `device`."""
    from imitation.train import TrainConfig, train_bc
    from policies.gnn import GNNConfig

    data = _bc_data()
    config = TrainConfig(epochs=repeats + 1, batch_size=batch_size, val_fraction=0.0)
    result = train_bc(data, GNNConfig(k_hops=2), config, progress=False, device=device)
    return statistics.median(row["samples_per_s"] for row in result.history[1:])


def bc_training_samples_per_second(repeats: int) -> tuple[float, str]:
    from imitation.train import TrainConfig

    batch_size = TrainConfig().batch_size
    return (_bc_samples_per_second(repeats, batch_size),
            f"samples/s, BC training, K=2, batch {batch_size} (the default), CPU (target >= 70,000)")


def bc_training_batch_256_samples_per_second(repeats: int) -> tuple[float, str]:
    return _bc_samples_per_second(repeats, 256), "samples/s, BC training, K=2, batch 256, CPU"


def _gnn_actions_per_second(repeats: int, batch: int) -> tuple[float, str]:
    """Robot actions per second of the shipped paper-k2 `GNNPolicy.act_batch` on B fixed states
    (the paper config's starts; the env's own work excluded), about 1,000 graphs per repeat."""
    import torch

    from policies.gnn import GNNPolicy

    policy = GNNPolicy.pretrained("paper-k2")
    sim = CoverageSim(n_envs=batch)
    sim.reset(seeds=list(range(batch)))
    policy.reset_batch(sim)
    state = sim.features(), sim.moments.adjacency, sim.positions
    calls = max(1, 1000 // batch)

    def act() -> None:
        for _ in range(calls):
            policy.act_batch(*state)

    rate = calls * batch * sim.config.n_robots / median_seconds(act, repeats)
    return rate, f"robot actions/s, paper-k2 act_batch, B={batch} N=10, {torch.get_num_threads()} torch threads"


def gnn_inference_1_actions_per_second(repeats: int) -> tuple[float, str]:
    return _gnn_actions_per_second(repeats, 1)


def gnn_inference_100_actions_per_second(repeats: int) -> tuple[float, str]:
    return _gnn_actions_per_second(repeats, 100)


def _coveragecontrol_step_ms(repeats: int, batch: int, n_robots: int = 32) -> float:
    """Median ms of one `CoverageSim.step` of coverage_env/CoverageControl-v0 (1024², N = 32, square
    sensor, explored maps and their features, comm-range graph) plus its map observations
    (``obs_mode="maps"``), for `batch` worlds (of `n_robots` robots)."""
    sim = CoverageSim(CoverageConfig.coveragecontrol(obs_mode="maps", n_robots=n_robots), n_envs=batch)
    sim.reset(seeds=list(range(batch)))
    rng = np.random.default_rng(0)
    actions = [rng.normal(size=(batch, n_robots, 2)) * 5.0 for _ in range(8)]

    def steps() -> None:
        for action in actions:
            sim.step(action)
            sim.features()
            sim.map_observations()

    return 1e3 * median_seconds(steps, repeats) / len(actions)


def coveragecontrol_step_1_ms(repeats: int) -> tuple[float, str]:
    return (_coveragecontrol_step_ms(repeats, 1),
            "ms per step, CoverageControl-v0, B=1, N=32, memory, features and map observations")


def coveragecontrol_step_16_ms(repeats: int) -> tuple[float, str]:
    return (_coveragecontrol_step_ms(repeats, 16) / 16,
            "ms per env-step, CoverageControl-v0, B=16, N=32, memory, features and map observations")


def coveragecontrol_state_bytes(repeats: int) -> tuple[float, str]:
    """Explored-map state per env after a 600-step DecentralizedCVT episode (the runs grow as
    robots cross their old windows)."""
    from policies import DecentralizedCVT

    sim = CoverageSim(CoverageConfig.coveragecontrol(), n_envs=1)
    sim.reset(seeds=[0])
    policy = DecentralizedCVT()
    policy.reset_batch(sim)
    while not sim.truncated().all():
        sim.step(policy.act_batch(sim))
    sizes = sim.state_bytes()
    explored = sum(sizes[k] for k in ("explored", "explored_counts", "union_explored", "union_counts"))
    return float(explored), (f"bytes of explored-map state per env after 600 steps (float32 maps: "
                             f"{32 * 1024 * 1024 * 4:,}; all state {sum(sizes.values()):,} B)")


def _coveragecontrol_data(folder: str, episodes: int) -> dict:
    """Generate `episodes` ClairvoyantCVT episodes of CoverageControl-v0 with maps, one state in 5
    (the shipped coveragecontrol-lpac model's data settings), on all cores; the manifest."""
    from imitation.dataset import generate

    config = CoverageConfig.coveragecontrol(obs_mode="maps")
    return generate(folder, config, episodes, shard_size=5, expert={"policy": "ClairvoyantCVT"}, progress=False,
                    sample_every=5)


def coveragecontrol_generation_episodes_per_second(repeats: int) -> tuple[float, str]:
    """Expert data for CoverageControl-v0: episodes per second and bytes on disk per robot sample."""
    import tempfile
    from pathlib import Path

    episodes, sizes = 10, []

    def run() -> None:
        with tempfile.TemporaryDirectory() as folder:
            manifest = _coveragecontrol_data(folder, episodes)
            samples = episodes * len(range(0, manifest["config"]["max_cycles"], 5)) * manifest["config"]["n_robots"]
            sizes.append(sum(f.stat().st_size for f in Path(folder).glob("shard-*.npz")) / samples)

    seconds = median_seconds(run, max(1, repeats // 2))
    return episodes / seconds, (f"ClairvoyantCVT episodes/s, CoverageControl-v0 with maps, 1 state in 5, all cores; "
                                f"{statistics.median(sizes):,.0f} B on disk per robot sample (compressed float16 maps)")


def coveragecontrol_training_samples_per_second(repeats: int) -> tuple[float, str]:
    """BC throughput of the coveragecontrol-lpac architecture (`GNNConfig.coveragecontrol`) at
    batch 32 graphs, in robot samples (one robot's maps, features and label) per second."""
    import tempfile

    from imitation.dataset import load
    from imitation.train import TrainConfig, train_bc
    from policies.gnn import GNNConfig

    with tempfile.TemporaryDirectory() as folder:
        _coveragecontrol_data(folder, 4)
        data = load(folder)
    config = TrainConfig(epochs=repeats + 1, batch_size=32, val_fraction=0.0)
    result = train_bc(data, GNNConfig.coveragecontrol(), config, progress=False)
    graphs_per_second = statistics.median(row["samples_per_s"] for row in result.history[1:])
    return graphs_per_second * data["features"].shape[2], "robot samples/s, BC, GNNConfig.coveragecontrol(), batch 32 graphs x 32 robots, CPU"


def torchrl_env_steps_per_second(repeats: int) -> tuple[float, str]:
    """Env steps/s of `CoverageTorchRLEnv` at B = 256 with random actions, beside SuperSuit +
    SB3's vectorized route over the same PettingZoo env (256 copies, one agent slot per robot),
    both measured here, in this call. Both give the paper's observations only (the TorchRL env
    without its optional area offsets, which cost one more kernel call per step)."""
    import supersuit

    from coverage_env.torchrl_env import CoverageTorchRLEnv

    batch, steps = 256, 16
    env = CoverageTorchRLEnv(num_envs=batch, area_offsets=False)
    state = {"td": env.reset()}

    def torchrl_steps() -> None:
        td = state["td"]
        for _ in range(steps):
            td = env.step_mdp(env.rand_step(td))
        state["td"] = td

    vec = supersuit.concat_vec_envs_v1(supersuit.pettingzoo_env_to_vec_env_v1(CoverageEnv()), batch, num_cpus=0,
                                       base_class="stable_baselines3")
    vec.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (vec.num_envs, 2)).astype(np.float32)

    def supersuit_steps() -> None:
        for _ in range(steps):
            vec.step(actions)

    ours = batch * steps / median_seconds(torchrl_steps, repeats)
    theirs = batch * steps / median_seconds(supersuit_steps, repeats)
    return ours, (f"env steps/s, TorchRL env B={batch}; SuperSuit+SB3 route {theirs:,.0f}: "
                  f"{ours / theirs:.1f}x (target >= 10x)")


#: Team sizes of `swarm_scaling`: the paper's world scaled by k = N / 10 at constant density.
SWARM_SIZES = (10, 40, 160, 640, 2560)


def step_seconds(config: CoverageConfig, steps: int, warm_up: int = 10, seed: int = 0) -> tuple[float, float]:
    """Median wall time and median CPU time (of this process, all its threads) of one
    `CoverageSim.step` (B = 1, random actions of the speed limit's scale) over `steps` steps after
    `warm_up` steps. Where other processes share the cores, the CPU time is the closer to the
    work: a long step waits for time slices, a short one rarely."""
    sim = CoverageSim(config, n_envs=1)
    sim.reset(seeds=[seed])
    rng = np.random.default_rng(seed)
    actions = rng.normal(size=(warm_up + steps, 1, config.n_robots, 2)) * config.max_speed
    wall, cpu = [], []
    for action in actions:
        start, start_cpu = time.perf_counter(), time.process_time()
        sim.step(action)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall[warm_up:]), statistics.median(cpu[warm_up:])


def swarm_scaling(repeats: int, out: Path) -> tuple[float, str]:
    """Per-robot cost of `CoverageSim.step` (B = 1) at N = `SWARM_SIZES` on `swarm_config`
    worlds: medians of 8 x `repeats` steps after 10 warm-up steps. Writes the table
    (swarm-scaling.txt) and the plot of step time (wall and CPU) against N (swarm-scaling.png)
    into `out`;
    returns the largest per-robot cost over the smallest."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measured = {n: step_seconds(swarm_config(n), 8 * repeats) for n in SWARM_SIZES}
    seconds = {n: wall for n, (wall, _) in measured.items()}
    per_robot = {n: s / n for n, s in seconds.items()}
    cpu_per_robot = {n: cpu / n for n, (_, cpu) in measured.items()}
    ratio = max(per_robot.values()) / min(per_robot.values())
    cpu_ratio = max(cpu_per_robot.values()) / min(cpu_per_robot.values())
    lines = ["# CoverageSim.step, B = 1, paper config scaled at constant density (benchmarks.swarm.swarm_config): "
             f"medians of {8 * repeats} steps after 10 warm-up steps; {numba.get_num_threads()} numba threads",
             f"{'N':>6} {'world':>13} {'step ms':>10} {'per robot us':>13} {'CPU ms':>10} {'CPU per robot us':>17}"]
    for n in SWARM_SIZES:
        config = swarm_config(n)
        lines.append(f"{n:>6} {f'{config.width:g} x {config.length:g}':>13} {1e3 * seconds[n]:>10.3f} "
                     f"{1e6 * per_robot[n]:>13.2f} {1e3 * measured[n][1]:>10.3f} {1e6 * cpu_per_robot[n]:>17.2f}")
    lines.append(f"largest / smallest per-robot cost: {ratio:.2f} wall, {cpu_ratio:.2f} CPU (target <= 2); "
                 f"N = 640: {1e3 * seconds[640]:.2f} ms (target <= 1.5)")
    out.mkdir(parents=True, exist_ok=True)
    (out / "swarm-scaling.txt").write_text("\n".join(lines) + "\n")
    figure, axes = plt.subplots(figsize=(5.0, 3.6))
    sizes = np.array(SWARM_SIZES)
    axes.loglog(sizes, [1e3 * seconds[n] for n in SWARM_SIZES], "o-", label="coverage_env, wall time")
    axes.loglog(sizes, [1e3 * measured[n][1] for n in SWARM_SIZES], "s--", label="coverage_env, CPU time")
    axes.loglog(sizes, 1e3 * measured[SWARM_SIZES[0]][1] * sizes / sizes[0], ":", color="grey", label="linear in N")
    axes.set_xlabel("robots N (constant density)")
    axes.set_ylabel("ms per step (B = 1)")
    axes.set_title("CoverageSim.step against the team size")
    axes.legend()
    figure.tight_layout()
    figure.savefig(out / "swarm-scaling.png", dpi=120)
    plt.close(figure)
    table = ", ".join(f"N={n}: {1e3 * seconds[n]:.3g} ms ({1e6 * per_robot[n]:.3g} us/robot)" for n in SWARM_SIZES)
    return ratio, (f"largest/smallest per-robot step cost (target <= 2; CPU time {cpu_ratio:.2f}); {table}; "
                   f"N=640 target <= 1.5 ms; table and plot in {out}")


def coveragecontrol_step_128_ms(repeats: int) -> tuple[float, str]:
    return (_coveragecontrol_step_ms(repeats, 1, 128),
            "ms per step, CoverageControl-v0 world with N=128, B=1, memory, features and map observations")


def coveragecontrol_step_512_ms(repeats: int) -> tuple[float, str]:
    return (_coveragecontrol_step_ms(repeats, 1, 512),
            "ms per step, CoverageControl-v0 world with N=512, B=1, memory, features and map observations")


def coveragecontrol_state_512_bytes(repeats: int) -> tuple[float, str]:
    """`CoverageSim.state_bytes()` per env at N = 512 on the CoverageControl-v0 world with maps,
    after 64 random steps, beside N = 128: the bytes per robot of every array that grows with N."""
    sizes = {}
    for n in (128, 512):
        sim = CoverageSim(CoverageConfig.coveragecontrol(obs_mode="maps", n_robots=n), n_envs=1)
        sim.reset(seeds=[0])
        rng = np.random.default_rng(0)
        for _ in range(64):
            sim.step(rng.normal(size=(1, n, 2)) * 5.0)
        sizes[n] = sim.state_bytes()
    growth = ", ".join(f"{name} {sizes[512][name]:,} B ({sizes[512][name] / sizes[128][name]:.2f}x N=128's)"
                       for name in sizes[512] if sizes[512][name] != sizes[128][name])
    return float(sum(sizes[512].values())), f"bytes of state per env, CoverageControl-v0 world, N=512, after 64 steps; " \
                                              f"growing with N (512 = 4x 128): {growth}"


# ------------------------------------------------------------- learning on each device
#: The PPO run the RL figures time: B = 64 paper-config episodes (T = 64) per iteration, 4 epochs
#: of minibatches of 2048 steps, validated on one episode.
_RL_ENVS = 64


def _device_or_skip(name: str) -> tuple[Any, str]:
    """(torch device, its description) for `name`, or (None, why it is skipped) on a machine
    without it (`imitation.device.resolve_device`)."""
    from imitation.device import device_description, resolve_device

    try:
        device = resolve_device(name)
    except ValueError as error:
        return None, f"skipped: {error}"
    return device, device_description(device)


def bc_training_cuda_samples_per_second(repeats: int) -> tuple[float, str]:
    """`bc_training` (K = 2, the default batch) trained on the CUDA GPU; NaN and skipped without one."""
    from imitation.train import TrainConfig

    device, described = _device_or_skip("cuda")
    if device is None:
        return math.nan, described
    batch_size = TrainConfig().batch_size
    return (_bc_samples_per_second(repeats, batch_size, device),
            f"samples/s, BC training, K=2, batch {batch_size}, on {described}")


def _rl_samples_per_second(repeats: int, name: str) -> tuple[float, str]:
    """PPO env steps per second of whole iterations (collection and update), median of `repeats`
    iterations after a warm-up one, with the networks on device `name`; the collection's and the
    update's own rates beside it. NaN and skipped on a machine without the device."""
    from imitation.rl import RLConfig, train_ppo
    from policies.gnn import CoverageGNN, GNNConfig

    device, described = _device_or_skip(name)
    if device is None:
        return math.nan, described
    config = RLConfig(num_envs=_RL_ENVS, iterations=repeats + 1, validation_seeds=(RLConfig().validation_seeds[0], 1),
                      eval_every=repeats + 1)
    env_config = CoverageConfig()
    result = train_ppo(CoverageGNN(GNNConfig(k_hops=2)), env_config, config, levels={"Lloyd": 0.0}, progress=False,
                       device=device)
    rows = result.history[2:]  # the initial validation, then the warm-up iteration
    steps = _RL_ENVS * env_config.max_cycles
    whole = statistics.median(steps / (row["collect_s"] + row["update_s"]) for row in rows)
    collect = statistics.median(steps / row["collect_s"] for row in rows)
    update = statistics.median(row["update_samples_per_s"] for row in rows)
    return whole, (f"env steps/s, PPO iterations (B={_RL_ENVS}, T={env_config.max_cycles}, K=2), networks on "
                   f"{described}; collection {collect:,.0f} steps/s, update {update:,.0f} samples/s")


def rl_training_cpu_samples_per_second(repeats: int) -> tuple[float, str]:
    return _rl_samples_per_second(repeats, "cpu")


def rl_training_cuda_samples_per_second(repeats: int) -> tuple[float, str]:
    return _rl_samples_per_second(repeats, "cuda")


FIGURES: dict[str, Callable[[int], tuple[float, str]]] = {
    "env_step": env_steps_per_second,
    "sim_batched": sim_robot_steps_per_second,
    "kernel_1024": kernel_1024_ms,
    "expert_plan": expert_plan_ms,
    "expert_1024": expert_1024_seconds,
    "data_generation": data_generation_episodes_per_second,
    "bc_training": bc_training_samples_per_second,
    "bc_training_256": bc_training_batch_256_samples_per_second,
    "bc_training_cuda": bc_training_cuda_samples_per_second,
    "rl_training_cpu": rl_training_cpu_samples_per_second,
    "rl_training_cuda": rl_training_cuda_samples_per_second,
    "gnn_inference_1": gnn_inference_1_actions_per_second,
    "gnn_inference_100": gnn_inference_100_actions_per_second,
    "coveragecontrol_step_1": coveragecontrol_step_1_ms,
    "coveragecontrol_step_16": coveragecontrol_step_16_ms,
    "coveragecontrol_state": coveragecontrol_state_bytes,
    "coveragecontrol_step_128": coveragecontrol_step_128_ms,
    "coveragecontrol_step_512": coveragecontrol_step_512_ms,
    "coveragecontrol_state_512": coveragecontrol_state_512_bytes,
    "swarm_scaling": swarm_scaling,
    "coveragecontrol_generation": coveragecontrol_generation_episodes_per_second,
    "coveragecontrol_training": coveragecontrol_training_samples_per_second,
    "torchrl_env": torchrl_env_steps_per_second,
}


#: Figures that write files into ``--out`` (they take it as a second argument).
FILE_FIGURES = ("swarm_scaling",)

#: Figures measured beside CoverageControl itself; they need ``--coveragecontrol-python``.
REFERENCE_FIGURES: dict[str, Callable[[int, str], tuple[float, str]]] = {
    "coveragecontrol_vs_step": coveragecontrol_speed.full_step_ratio,
    "coveragecontrol_vs_cells": coveragecontrol_speed.whole_cells_ratio,
    "coveragecontrol_vs_expert": coveragecontrol_speed.expert_ratio,
}


def run(args: argparse.Namespace) -> dict[str, float]:
    python = args.coveragecontrol_python
    available = {**FIGURES, **REFERENCE_FIGURES} if python else FIGURES
    names = args.only or list(available)
    unknown = sorted(set(names) - set(FIGURES) - set(REFERENCE_FIGURES))
    if unknown:
        raise SystemExit(f"unknown figure(s) {unknown}; known: {sorted({**FIGURES, **REFERENCE_FIGURES})}")
    if not python and set(names) & set(REFERENCE_FIGURES):
        raise SystemExit(f"{sorted(set(names) & set(REFERENCE_FIGURES))} need --coveragecontrol-python")
    results = {}
    for name in names:
        if name in FILE_FIGURES:
            value, unit = FIGURES[name](args.repeats, args.out)
        elif name in FIGURES:
            value, unit = FIGURES[name](args.repeats)
        else:
            value, unit = REFERENCE_FIGURES[name](args.repeats, python)
        results[name] = value
        print(f"{name:<26}{value:>14,.3f}  {unit}", flush=True)
    return results
