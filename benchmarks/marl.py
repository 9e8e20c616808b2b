"""`python -m benchmarks marl`: TorchRL's sota MAPPO (or IPPO) recipe on ``coverage_env/CoverageRL-v0``
for a wall-clock budget, its evaluation return against Lloyd's on the same episodes.

The algorithm is that of TorchRL's ``sota-implementations/multiagent/mappo_ippo.py`` on the native
`CoverageTorchRLEnv` built as the recipe builds `VmasEnv` (group "agents", B envs of T steps per
batch): a shared-parameter MLP actor (TanhNormal within the action bounds) and MLP critic
(centralised for MAPPO: every robot's observation), a `Collector` whose postproc expands the env's
done flags to the reward's shape (the recipe's ``DoneTransform``), GAE and the clipped PPO loss
without advantage normalization, Adam with gradient-norm clipping. The recipe's sizes (60,000
frames a batch, 45 epochs, 256 cells) are for a GPU; the defaults here fit 2 CPU cores.

Training episodes come from `RL_TRAINING`, the evaluation episodes from `VALIDATION`. The
evaluation is the recipe's: the deterministic policy on every evaluation episode, the return summed
over the episode and averaged over robots (here reward_scale (J(p_T) - J(p_0)), every robot's
reward being the team's), and Lloyd's law on the same episodes gives the reference. Writes
``OUT/results.json`` (settings, CPU, every evaluation, Lloyd's) and prints one line per evaluation.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from coverage_env import RL_FIELDS, RL_ID
from coverage_env.cli import nonnegative_float, nonnegative_int, output_folder, positive_float, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import write_json_atomic
from coverage_env.seeds import RL_TRAINING, VALIDATION, check_disjoint

GROUP = "agents"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=positive_float, default=300.0,
                        help="wall-clock budget of training and its evaluations")
    parser.add_argument("--threads", type=positive_int, default=2, help="torch threads")
    parser.add_argument("--ippo", action="store_true", help="IPPO (each robot's own critic input), not MAPPO")
    parser.add_argument("--num-envs", type=positive_int, default=32, help="envs per batch, of T steps each")
    parser.add_argument("--epochs", type=positive_int, default=4, help="passes over each batch")
    parser.add_argument("--minibatch", type=positive_int, default=256, help="minibatch size in frames")
    parser.add_argument("--lr", type=positive_float, default=3e-4, help="Adam's learning rate")
    parser.add_argument("--cells", type=positive_int, default=128, help="width of the MLPs' two layers")
    parser.add_argument("--gamma", type=positive_float, default=0.9, help="discount")
    parser.add_argument("--lmbda", type=positive_float, default=0.9, help="GAE lambda")
    parser.add_argument("--entropy", type=nonnegative_float, default=0.0, help="entropy coefficient")
    parser.add_argument("--eval-episodes", type=positive_int, default=64, help="evaluation episodes")
    parser.add_argument("--eval-every", type=positive_int, default=5, help="evaluate every this many batches")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="torch seed")
    parser.add_argument("--out", type=output_folder, default=Path("runs/marl"), help="output folder")


def run(args: argparse.Namespace) -> dict:
    if not (0 < args.gamma <= 1 and 0 < args.lmbda <= 1):
        raise ValueError(f"--gamma {args.gamma} and --lmbda {args.lmbda}: each must lie in (0, 1]")
    config = CoverageConfig(**RL_FIELDS)
    frames_per_batch = args.num_envs * config.max_cycles
    if args.minibatch > frames_per_batch:
        raise ValueError(f"--minibatch {args.minibatch}: larger than a batch, --num-envs x T = {frames_per_batch}")
    eval_seeds = VALIDATION.seeds(args.eval_episodes)
    check_disjoint(training=RL_TRAINING.seeds(), evaluation=eval_seeds)

    import torch

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    env, eval_env = _envs(config, args.num_envs, len(eval_seeds))
    policy, critic = recipe_modules(env, centralised=not args.ippo, cells=args.cells)
    lloyd = lloyd_return(config, eval_seeds)
    settings = {key: (str(value) if isinstance(value, Path) else value) for key, value in vars(args).items()}
    record = {
        "task": RL_ID, "algorithm": "IPPO" if args.ippo else "MAPPO", "settings": settings,
        "frames_per_batch": frames_per_batch, "eval_seeds": [eval_seeds.start, eval_seeds.stop - 1],
        "cpu": _cpu(), "lloyd_return": lloyd, "evaluations": [],
    }
    print(f"Lloyd: evaluation return {lloyd:.4f} on {len(eval_seeds)} episodes")
    evaluate = lambda: evaluation_return(eval_env, policy, eval_seeds)  # noqa: E731
    for entry in train(env, policy, critic, args, evaluate, frames_per_batch):
        record["evaluations"].append(entry)
        print(f"{entry['seconds']:7.1f} s  {entry['frames']:9d} frames  evaluation return {entry['return']:.4f}")
        write_json_atomic(args.out / "results.json", record)
    best = max(entry["return"] for entry in record["evaluations"])
    record["best_return"], record["beats_lloyd"], record["cpu_after"] = best, best > lloyd, _cpu()
    write_json_atomic(args.out / "results.json", record)
    print(f"best evaluation return {best:.4f} vs Lloyd's {lloyd:.4f} -> {args.out / 'results.json'}")
    return record


def _envs(config: CoverageConfig, num_envs: int, eval_episodes: int):
    from torchrl.envs import RewardSum, TransformedEnv

    from coverage_env.torchrl_env import CoverageTorchRLEnv

    env = CoverageTorchRLEnv(config, num_envs=num_envs, area_offsets=False, group=GROUP)
    env.set_seed(RL_TRAINING.first)
    env = TransformedEnv(env, RewardSum(in_keys=[env.reward_key], out_keys=[(GROUP, "episode_reward")]))
    return env, CoverageTorchRLEnv(config, num_envs=eval_episodes, area_offsets=False, group=GROUP)


def recipe_modules(env, centralised: bool, cells: int):
    """The recipe's actor (shared MLP -> TanhNormal in the action bounds) and critic (shared MLP,
    centralised for MAPPO) for the env's group."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal, ValueOperator

    group = env.action_key[0]
    spec = env.full_action_spec_unbatched[env.action_key]
    inputs = env.observation_spec[group, "observation"].shape[-1]
    mlp = dict(n_agents=env.n_agents, share_params=True, depth=2, num_cells=cells, activation_class=nn.Tanh)
    actor = nn.Sequential(MultiAgentMLP(inputs, 2 * spec.shape[-1], centralised=False, **mlp), NormalParamExtractor())
    policy = ProbabilisticActor(
        TensorDictModule(actor, in_keys=[(group, "observation")], out_keys=[(group, "loc"), (group, "scale")]),
        spec=env.full_action_spec_unbatched, in_keys=[(group, "loc"), (group, "scale")], out_keys=[env.action_key],
        distribution_class=TanhNormal, distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=True,
    )
    critic = ValueOperator(MultiAgentMLP(inputs, 1, centralised=centralised, **mlp), in_keys=[(group, "observation")])
    return policy, critic


def done_transform(reward_key, done_keys):
    """The recipe's collector postproc: each done flag of `done_keys` also written beside the reward,
    expanded to its shape (what the loss's GAE reads per robot)."""
    from torchrl.envs import Transform

    class DoneTransform(Transform):
        def forward(self, tensordict):
            shape = tensordict.get(("next", reward_key)).shape
            for key in done_keys:
                name = key[-1] if isinstance(key, tuple) else key
                flag = tensordict.get(("next", key)).unsqueeze(-1).expand(shape)
                tensordict.set(("next", *reward_key[:-1], name), flag)
            return tensordict

    return DoneTransform()


def train(env, policy, critic, args: argparse.Namespace, evaluate, frames_per_batch: int):
    """The recipe's loop until `args.seconds` have passed; yields an evaluation (seconds, frames,
    return) before the first batch, every `args.eval_every` batches and at the end."""
    import torch
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    group = env.action_key[0]
    collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=-1,
                          postproc=done_transform(env.reward_key, env.done_keys))
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames_per_batch), sampler=SamplerWithoutReplacement(),
                                    batch_size=args.minibatch)
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2,
                              entropy_coeff=args.entropy, normalize_advantage=False)
    loss_module.set_keys(reward=env.reward_key, action=env.action_key, done=(group, "done"),
                         terminated=(group, "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    optimizer = torch.optim.Adam(loss_module.parameters(), args.lr)
    start, frames = time.perf_counter(), 0
    yield {"seconds": 0.0, "frames": 0, "return": evaluate()}
    for batch, data in enumerate(collector, start=1):
        with torch.no_grad():
            loss_module.value_estimator(data, params=loss_module.critic_network_params,
                                        target_params=loss_module.target_critic_network_params)
        frames += data.numel()
        buffer.extend(data.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(frames_per_batch // args.minibatch):
                terms = loss_module(buffer.sample())
                (terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]).backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 40.0)
                optimizer.step()
                optimizer.zero_grad()
        collector.update_policy_weights_()
        out_of_time = time.perf_counter() - start >= args.seconds
        if batch % args.eval_every == 0 or out_of_time:
            yield {"seconds": round(time.perf_counter() - start, 1), "frames": frames, "return": evaluate()}
        if out_of_time:
            break
    collector.shutdown()


def evaluation_return(env, policy, seeds: range) -> float:
    """The recipe's evaluation return: the deterministic policy on the episodes of `seeds`, the
    reward summed over each episode and averaged over robots, then over episodes."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.config.max_cycles, policy, tensordict=env.reset_with_seeds(list(seeds)),
                              auto_reset=False, break_when_any_done=False)
    return float(rollout.get(("next", *env.reward_key)).sum(1).mean().item())


def lloyd_return(config: CoverageConfig, seeds: range) -> float:
    """Lloyd's law's return on the same episodes, the same measure as `evaluation_return`."""
    from coverage_env.sim import CoverageSim
    from policies import LloydPolicy

    sim = CoverageSim(config, n_envs=len(seeds))
    sim.reset(seeds=list(seeds))
    lloyd = LloydPolicy()
    lloyd.reset_batch(sim)
    total = np.zeros(len(seeds))
    for _ in range(config.max_cycles):
        total += sim.step(lloyd.act_batch(sim))
    return float(total.mean())


def _cpu() -> dict:
    """The CPU model, its core count and the 1-minute load average (what else ran on it)."""
    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as info:
            model = next((line.split(":", 1)[1].strip() for line in info if line.startswith("model name")), model)
    except OSError:
        pass
    return {"model": model, "cores": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2)}
