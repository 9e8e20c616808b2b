"""PPO for the GNN controller on the batched TorchRL env: MAPPO from scratch, or fine-tuning of an
imitation checkpoint.

Algorithm (TorchRL's pieces: `coverage_env.torchrl_env.CoverageTorchRLEnv`, `ProbabilisticActor`,
`GAE`, `ClipPPOLoss`):

* **Actor** (decentralized, parameter-shared): `CoverageGNN`, the same network and input as the
  imitation models. Its output μ (the robot's raw action) is turned into the mean of a Gaussian by
  the speed limit the env applies anyway, m = μ · min(1, v_max / ‖μ‖), with a state-independent
  learned log-std (one per action axis). The deployed controller is the mean: `GNNPolicy(model,
  action_gain=1)` computes exactly limit_speed(μ), so no gain is chosen afterwards. Why a
  state-independent std: it leaves the network unchanged (a fine-tuned model is a plain
  `CoverageGNN` checkpoint, and fine-tuning starts from the imitation policy exactly), it is the
  usual choice of PPO for continuous control (fewer ways to collapse), and the exploration it
  gives is the same at every state. Why the mean is speed-limited before the noise is added: the
  imitation models need a gain of 30-100 (outputs far above v_max), and noise added to such a
  μ before the env's clipping would change the executed direction by σ/‖μ‖ only: no exploration.
  Samples are not squashed; the env scales them down to v_max (the log-probability is of the sample).
* **Fine-tuning** folds the checkpoint's action gain g into the decoder's last layer (weights and
  bias times g, `fold_gain`): the model with gain 1 is then exactly the imitation policy at gain g.
* **Critic** (centralized): an MLP over the env's global "state" (positions, features, t / T, J,
  and the density's mixture parameters: privileged, used in training only), one value per
  environment shared by its robots (the team reward); with ``credit="robot"`` N outputs, output
  i robot i's value (the state lists the robots in their order), so GAE runs per robot. Without
  the density the critic cannot tell a good episode from a lucky one (docs/rl.md compares the
  two). A first `critic_warmup` iterations update the critic only, so that a fine-tuned actor is
  not moved by a random critic.
* **Reward**: delta J (``reward_mode="delta"``) with γ = 1: the return from t = 0 is
  J(p_T) − J(p_0), the evaluation's final J up to a constant the policy cannot change, so PPO
  optimizes the quantity we measure. The horizon T is part of the task (the state holds t / T), so
  the last step of an episode is treated as terminal in GAE (no bootstrap past T). Rewards are
  multiplied by `reward_scale` for the critic. Every robot gets all of it unless ``credit="robot"``.
* **Credit** (`credit`): "team" gives every robot the team reward. "robot" gives robot i its own
  term of it (`CoverageTorchRLEnv(robot_rewards=True)`), −(cost_i(p_t) − cost_i(p_{t−1})) (or
  −cost_i(p_t) for "coverage"), cost_i = ∫_{V_i} ‖p_i − q‖² φ(q) dq the cost of its Voronoi cell
  (J = −Σ_i cost_i), with the per-robot critic. Summed over the robots these are the team reward,
  but robot i's advantage then carries the exploration noise of its own move and its neighbours'
  (the robots whose moves change its cell) instead of that of all N robots: lower variance. It is
  biased: robot i's move also changes its neighbours' cell costs (their shared boundaries move),
  and that part of the move's effect on J is credited to the neighbours, not to i, so a move that
  hands cost to a neighbour looks better to i than it is for the team.
* PPO: GAE(γ, λ), clipped surrogate, entropy bonus, value loss, gradient-norm clipping (actor and
  critic separately), linear learning-rate decay to 0 over the budget (iterations or minutes,
  whichever ends first), an optional behaviour-cloning term ``bc_coef · ‖m − m_init‖²`` to the
  initial policy's mean, decayed linearly to 0 over the first `bc_decay` of the budget.
* Every iteration resets all B envs to episodes of consecutive seeds (``first_seed + i·B + b``)
  and collects one full episode each (B·T steps); the mean final J of a fixed validation set
  (deterministic mean policy, `validation_seeds`) is measured every `eval_every` iterations and the
  best model by it is kept (selection on validation seeds only).

Outputs: a checkpoint (`policies.gnn.save_checkpoint`, the metadata of BC's
`imitation.train.checkpoint_metadata` plus ``"rl"``), a CSV log, TensorBoard if asked, a learning
curve PNG, and a state file (atomic writes every `state_every` iterations) from which a killed run
resumes (`resume=True`) where its last state was written. A NaN or inf loss or weight raises
`imitation.train.TrainingDiverged`.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import torch
from torch import nn
from tqdm.auto import tqdm

from coverage_env.cli import fraction, nonnegative_float, nonnegative_int, positive_float, positive_int
from coverage_env.config import CoverageConfig
from coverage_env.files import atomic_write
from coverage_env.seeds import RL_TRAINING, VALIDATION
from imitation.device import device_description, resolve_device
from imitation.train import (
    TrainingDiverged,
    checkpoint_metadata,
    final_reward,
    nonfinite_parameters,
    tensorboard_writer,
)
from policies.gnn import CoverageGNN, GNNPolicy, shift_operator

__all__ = ["RLConfig", "RLResult", "GNNActorNet", "StateCritic", "fold_gain", "train_ppo", "speed_limited"]

GROUP = "robots"


@dataclass
class RLConfig:
    """Hyperparameters of `train_ppo`. Each field is an option of ``python -m imitation rl``
    (``--field-name``, made by `coverage_env.cli.add_dataclass_arguments`): its docstring is the
    option's help, and its ``metadata`` the option's parsing (``"type"``, ``"choices"``) and older
    spellings (``"aliases"``). `validation_seeds` is given as ``--validation-first-seed`` and
    ``--validation-episodes``."""

    num_envs: int = field(default=256, metadata={"type": positive_int})
    """B: environments (episodes) per iteration; an iteration collects B·T steps."""
    iterations: int = field(default=1000, metadata={"type": positive_int})
    """Upper bound on iterations (the budget is whichever of `iterations` and `minutes` ends first)."""
    minutes: float | None = field(default=None, metadata={"type": positive_float})
    """Wall-clock budget of the training (without the first validation); None: `iterations` only."""
    epochs: int = field(default=4, metadata={"type": positive_int})
    """PPO epochs over each iteration's batch."""
    minibatch: int = field(default=2048, metadata={"type": positive_int})
    """Graphs (env steps) per minibatch."""
    actor_full_batch: bool = False
    """Step the actor once per epoch on the gradient summed over all minibatches (the critic still
    steps per minibatch): fewer, less noisy actor steps, for fine-tuning a good policy."""
    lr: float = field(default=3e-4, metadata={"type": positive_float})
    """Actor learning rate (Adam), decayed linearly to 0."""
    critic_lr: float = field(default=1e-3, metadata={"type": positive_float})
    """Critic learning rate (Adam), decayed linearly to 0."""
    gamma: float = field(default=1.0, metadata={"type": fraction})
    """Discount γ of GAE, in (0, 1] (1: the return is the episode's change of J)."""
    lmbda: float = field(default=0.95, metadata={"type": fraction})
    """λ of GAE, in [0, 1]."""
    clip_epsilon: float = field(default=0.2, metadata={"type": positive_float, "aliases": ("--clip",)})
    """PPO's clipping ε of the probability ratio."""
    entropy_coef: float = field(default=1e-3, metadata={"type": nonnegative_float, "aliases": ("--entropy",)})
    """Weight of the entropy bonus (0: none)."""
    critic_coef: float = field(default=1.0, metadata={"type": nonnegative_float})
    """Weight of the critic's (L2) value loss."""
    max_grad_norm: float = field(default=1.0, metadata={"type": positive_float})
    """Gradient-norm clipping, of the actor and the critic separately."""
    init_std: float = field(default=0.5, metadata={"type": positive_float})
    """Initial standard deviation of the Gaussian (in units of v_max)."""
    reward_mode: str = field(default="delta", metadata={"choices": ("delta", "coverage")})
    """The env's reward (`CoverageConfig.reward_mode`): "delta", J(p_t) - J(p_{t-1}), whose return
    with γ = 1 is the final J up to a constant; or "coverage", J(p_t) each step."""
    credit: str = field(default="team", metadata={"choices": ("team", "robot")})
    """Credit assignment: "team", every robot gets the team reward and the critic gives one value
    per environment; or "robot", robot i gets its own Voronoi cell's term of the reward (with
    "delta", minus the change of its cell's cost) and the critic one value per robot, so GAE runs
    per robot. Lower variance, but biased (see imitation.rl's doc)."""
    reward_scale: float = field(default=0.1, metadata={"type": positive_float})
    """Factor on the rewards the critic and GAE see."""
    critic_hidden: int = field(default=256, metadata={"type": positive_int})
    """Width of the critic MLP's two hidden layers."""
    critic_warmup: int = field(default=0, metadata={"type": nonnegative_int})
    """First iterations that update the critic only."""
    bc_coef: float = field(default=0.0, metadata={"type": nonnegative_float})
    """Weight of ‖m − m_init‖² (mean over robots) to the initial policy's mean at the start."""
    bc_decay: float = field(default=0.5, metadata={"type": fraction})
    """Fraction of the budget over which `bc_coef` decays linearly to 0, in (0, 1]."""
    first_seed: int = field(default=RL_TRAINING.first, metadata={"type": nonnegative_int})
    """Training episodes use seeds first_seed, first_seed + 1, ... (B per iteration)."""
    validation_seeds: tuple[int, int] = (VALIDATION.first, 256)
    """(first seed, count) of the fixed validation set for selection and the learning curve."""
    eval_every: int = field(default=5, metadata={"type": positive_int})
    """Iterations between two validations (the last iteration is validated too)."""
    state_every: int = field(default=1, metadata={"type": positive_int})
    """Iterations between two writes of the state file (the last iteration's is written too)."""
    seed: int = field(default=0, metadata={"type": nonnegative_int})
    """torch's seed (sampling, minibatch order, the critic's and a new GNN's initial weights)."""
    threads: int | None = field(default=None, metadata={"type": positive_int})
    """torch CPU threads (None: torch's default)."""

    def __post_init__(self) -> None:
        positive, finite, fraction = "must be >= 1", "must be a finite number > 0", "must be in (0, 1]"
        checks = {
            "num_envs": (self.num_envs >= 1, positive), "iterations": (self.iterations >= 1, positive),
            "epochs": (self.epochs >= 1, positive), "minibatch": (self.minibatch >= 1, positive),
            "lr": (0 < self.lr < math.inf, finite), "critic_lr": (0 < self.critic_lr < math.inf, finite),
            "gamma": (0 < self.gamma <= 1, fraction), "lmbda": (0 <= self.lmbda <= 1, "must be in [0, 1]"),
            "clip_epsilon": (self.clip_epsilon > 0, "must be > 0"), "init_std": (0 < self.init_std < math.inf, finite),
            "reward_scale": (0 < self.reward_scale < math.inf, finite),
            "bc_coef": (0 <= self.bc_coef < math.inf, "must be a finite number >= 0"),
            "bc_decay": (0 < self.bc_decay <= 1, fraction),
            "eval_every": (self.eval_every >= 1, positive), "state_every": (self.state_every >= 1, positive),
            "reward_mode": (self.reward_mode in ("delta", "coverage"), "must be 'delta' or 'coverage'"),
            "credit": (self.credit in ("team", "robot"), "must be 'team' or 'robot'"),
            "minutes": (self.minutes is None or 0 < self.minutes < math.inf, "must be None or a finite number > 0"),
        }
        for name, (ok, why) in checks.items():
            if not ok:
                raise ValueError(f"RLConfig.{name}={getattr(self, name)!r}: {why}")
        self.validation_seeds = tuple(int(v) for v in self.validation_seeds)


@dataclass
class RLResult:
    """What `train_ppo` returns: the best model by validation and the record of the run."""

    model: CoverageGNN
    best_validation: float
    best_iteration: int
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    env_steps: int = 0
    levels: dict = field(default_factory=dict)
    model_robots: int | None = None
    device: str = "cpu"
    """Where the networks trained (`imitation.device.device_description`)."""

    def summary(self) -> dict[str, Any]:
        return {"best_validation_final_reward": self.best_validation, "best_iteration": self.best_iteration,
                "iterations_run": max((row["iteration"] for row in self.history), default=0),
                "seconds": round(self.seconds, 1), "env_steps": self.env_steps,
                "robot_steps": self.env_steps * (self.model_robots or 0), "device": self.device}


# ------------------------------------------------------------------------------------- modules
def speed_limited(mu: torch.Tensor, max_speed: float) -> torch.Tensor:
    """μ scaled down to norm `max_speed` where longer (`policies.base.limit_speed` in torch)."""
    norm = torch.linalg.vector_norm(mu, dim=-1, keepdim=True)
    return mu * torch.clamp(max_speed / norm.clamp_min(1e-12), max=1.0)


class GNNActorNet(nn.Module):
    """CoverageGNN -> (loc, scale) of the Gaussian over every robot's action; any leading dims."""

    def __init__(self, model: CoverageGNN, max_speed: float, init_std: float) -> None:
        super().__init__()
        self.gnn = model
        self.max_speed = float(max_speed)
        self.log_std = nn.Parameter(torch.full((2,), math.log(init_std)))

    def forward(self, observation, *rest):
        if self.gnn.config.area_offsets:
            offsets, adjacency, positions = rest
            x = torch.cat([observation, offsets], dim=-1)
        else:
            adjacency, positions = rest
            x = observation
        lead, n = x.shape[:-2], x.shape[-2]
        x = x.reshape(-1, n, x.shape[-1])
        shift = shift_operator(adjacency.reshape(-1, n, n), positions.reshape(-1, n, 2), self.gnn.config.edge_scale,
                               x.dtype)
        loc = speed_limited(self.gnn(x, shift), self.max_speed).reshape(*lead, n, 2)
        scale = self.log_std.exp().expand_as(loc)
        return loc, scale


class StateCritic(nn.Module):
    """Centralized critic: MLP over the global state (..., S) -> (..., N, 1): the team value copied
    to every robot, or with `per_robot` N outputs, output i robot i's value (the state lists the
    robots in their order)."""

    def __init__(self, state_size: int, n_robots: int, hidden: int = 256, per_robot: bool = False) -> None:
        super().__init__()
        self.n_robots = n_robots
        self.per_robot = per_robot
        self.net = nn.Sequential(nn.Linear(state_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                                 nn.Linear(hidden, n_robots if per_robot else 1))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        value = self.net(state)
        if self.per_robot:
            return value.unsqueeze(-1)
        return value.unsqueeze(-2).expand(*value.shape[:-1], self.n_robots, 1)


def fold_gain(model: CoverageGNN, gain: float) -> CoverageGNN:
    """A copy of `model` whose outputs are `gain` times the original's (decoder's last layer scaled)."""
    folded = copy.deepcopy(model)
    last = folded.decoder[-1]
    with torch.no_grad():
        last.weight.mul_(gain)
        last.bias.mul_(gain)
    return folded


def _modules(model: CoverageGNN, env: Any, config: RLConfig):
    from tensordict.nn import TensorDictModule
    from torchrl.modules import IndependentNormal, ProbabilisticActor

    keys = [(GROUP, "observation")] + ([(GROUP, "area_offsets")] if model.config.area_offsets else [])
    keys += ["adjacency", "positions"]
    net = GNNActorNet(model, env.max_speed, config.init_std)
    module = TensorDictModule(net, in_keys=keys, out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    actor = ProbabilisticActor(module, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
                               distribution_class=IndependentNormal, return_log_prob=True,
                               log_prob_key=(GROUP, "sample_log_prob"))
    critic_net = StateCritic(env.state_size, env.n_robots, config.critic_hidden, per_robot=config.credit == "robot")
    critic = TensorDictModule(critic_net, in_keys=["state"], out_keys=[(GROUP, "state_value")])
    return net, actor, critic_net, critic


# ------------------------------------------------------------------------------------ training
def train_ppo(
    model: CoverageGNN,
    env_config: CoverageConfig,
    config: RLConfig,
    initial_gain: float = 1.0,
    log_csv: Path | None = None,
    tensorboard: Path | None = None,
    state_path: Path | None = None,
    resume: bool = False,
    curve_png: Path | None = None,
    levels: dict | None = None,
    progress: bool = True,
    device: str | torch.device = "cpu",
) -> RLResult:
    """PPO on `model` (a `CoverageGNN`, trained or freshly initialised; see the module doc).

    `initial_gain` is folded into the model first (1 leaves it). `levels` ({"Lloyd": J, "Expert": J}
    on the validation set) are drawn on the learning curve and stored in the result; they are
    computed here (Lloyd only, and the expert if `levels` is None and the set is small) when not
    given. Returns the best model by validation final J (the initial model included), on the CPU.

    The actor, the critic and the updates run on `device` (`imitation.device.resolve_device`), and
    so does the batched env's tensordict (`CoverageTorchRLEnv(device=...)`: its sim steps on the
    CPU, its observations are moved there once per step for all B envs, the actions back), so the
    whole collected batch is on `device`. Validation runs `GNNPolicy`'s float64 path where the
    model is.
    """
    import warnings

    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    # The advantage is (…, N, 1) for a batch (…): normalizing over robots too is what we want.
    warnings.filterwarnings("ignore", message="You requested advantage normalization")

    from coverage_env.torchrl_env import CoverageTorchRLEnv

    device = resolve_device(device)
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    env_config = env_config.replace(reward_mode=config.reward_mode)
    env = CoverageTorchRLEnv(env_config, num_envs=config.num_envs, area_offsets=model.config.area_offsets,
                             robot_rewards=config.credit == "robot", device=device)
    model = fold_gain(model, initial_gain) if initial_gain != 1.0 else copy.deepcopy(model)
    model.train()
    initial = copy.deepcopy(model).requires_grad_(False)
    net, actor, critic_net, critic = _modules(model, env, config)
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=config.clip_epsilon, entropy_bonus=config.entropy_coef > 0,
                              entropy_coeff=config.entropy_coef, critic_coeff=config.critic_coef,
                              loss_critic_type="l2", normalize_advantage=True, functional=False)
    loss_module.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), value=(GROUP, "state_value"),
                         sample_log_prob=(GROUP, "sample_log_prob"), done=(GROUP, "done"),
                         terminated=(GROUP, "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.lmbda)
    gae = loss_module.value_estimator
    actor_keys = actor.module[0].in_keys
    initial_net = GNNActorNet(initial, env.max_speed, 1.0)
    loss_module.to(device)  # the actor, the critic and GAE's buffers
    initial_net.to(device)
    actor_opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    critic_opt = torch.optim.Adam(critic_net.parameters(), lr=config.critic_lr)

    val_first, val_count = config.validation_seeds
    val_seeds = list(range(val_first, val_first + val_count))
    state = {"iteration": 0, "elapsed": 0.0, "history": [], "best_validation": -math.inf, "best_iteration": -1,
             "best_state": None, "levels": dict(levels or {})}
    if resume and state_path is not None and Path(state_path).is_file():
        saved = torch.load(state_path, weights_only=True)
        net.load_state_dict(saved["actor"])
        critic_net.load_state_dict(saved["critic"])
        actor_opt.load_state_dict(saved["actor_optimizer"])
        critic_opt.load_state_dict(saved["critic_optimizer"])
        initial.load_state_dict(saved["initial"])
        torch.set_rng_state(saved["torch_rng"])
        meta = json.loads(saved["meta_json"])
        state.update(meta)
        state["best_state"] = saved["best_state"]
        if log_csv is not None:
            _rewrite_csv(Path(log_csv), state["history"])
    if not state["levels"].get("Lloyd"):
        from policies import LloydPolicy

        state["levels"]["Lloyd"] = final_reward(LloydPolicy(), env_config, val_seeds)
    writer = tensorboard_writer(tensorboard)

    deployed = GNNPolicy(model, action_gain=1.0)  # follows the training weights (see GNNPolicy)

    def validate() -> float:
        return final_reward(deployed, env_config, val_seeds)

    if state["best_state"] is None:  # the starting model is a candidate too
        score = validate()
        state["best_validation"], state["best_iteration"] = score, 0
        state["best_state"] = _snapshot(model)
        state["history"].append({"iteration": 0, "env_steps": 0, "seconds": 0.0, "validation_final_reward": score})
        _append_csv(log_csv, state["history"][-1], first=True)

    budget_s = None if config.minutes is None else 60.0 * config.minutes
    horizon = env_config.max_cycles
    steps_per_iter = config.num_envs * horizon
    bar = tqdm(total=config.iterations, initial=state["iteration"], desc="PPO", unit="it", disable=not progress)
    started = time.perf_counter() - state["elapsed"]

    def fraction_done() -> float:
        done = state["iteration"] / config.iterations
        if budget_s is not None:
            done = max(done, (time.perf_counter() - started) / budget_s)
        return min(done, 1.0)

    last = fraction_done() >= 1.0
    while not last:
        it = state["iteration"]
        frac = fraction_done()
        for opt, lr in ((actor_opt, config.lr), (critic_opt, config.critic_lr)):
            opt.param_groups[0]["lr"] = lr * (1.0 - frac)
        bc = config.bc_coef * max(0.0, 1.0 - frac / config.bc_decay)
        tick = time.perf_counter()
        seeds = [config.first_seed + it * config.num_envs + b for b in range(config.num_envs)]
        data = _collect(env, actor, seeds, horizon, config.reward_scale, gae, initial_net if bc > 0 else None,
                        actor_keys)
        collect_s = time.perf_counter() - tick
        final_j = data.get(("next", "coverage"))[:, -1, 0]
        flat = data.reshape(-1)
        tick = time.perf_counter()
        sums, updates = _update(flat, loss_module, net, critic_net, (actor_opt, critic_opt), config,
                                it < config.critic_warmup, bc, actor_keys, it)
        update_s = time.perf_counter() - tick
        state["iteration"] = it + 1
        row = {"iteration": it + 1, "env_steps": (it + 1) * steps_per_iter,
               "seconds": round(time.perf_counter() - started, 2), "train_final_reward": float(final_j.mean()),
               **{k: v / max(updates, 1) for k, v in sums.items()}, "std": float(net.log_std.detach().exp().mean()),
               "lr": actor_opt.param_groups[0]["lr"], "bc_coef": bc, "collect_s": round(collect_s, 3),
               "update_s": round(update_s, 3), "update_samples_per_s": round(config.epochs * steps_per_iter / update_s),
               "validation_final_reward": ""}
        last = fraction_done() >= 1.0
        evaluated = (it + 1) % config.eval_every == 0 or last
        if evaluated:
            score = validate()
            row["validation_final_reward"] = score
            if score > state["best_validation"]:
                state["best_validation"], state["best_iteration"] = score, it + 1
                state["best_state"] = _snapshot(model)
        state["history"].append(row)
        _append_csv(log_csv, row, first=False)
        if writer is not None:
            for key, value in row.items():
                if isinstance(value, (int, float)) and key != "iteration":
                    writer.add_scalar(key, value, row["env_steps"])
        bar.update(1)
        bar.set_postfix(J=f"{row['train_final_reward']:.1f}", best=f"{state['best_validation']:.1f}")
        state["elapsed"] = time.perf_counter() - started
        if state_path is not None and ((it + 1) % config.state_every == 0 or last):
            _save_state(Path(state_path), net, critic_net, (actor_opt, critic_opt), initial, state)
        if curve_png is not None and evaluated:
            learning_curve(state["history"], state["levels"], curve_png,
                           f"PPO, {config.num_envs} episodes/iteration, {state['elapsed'] / 60:.1f} min; validation: "
                           f"{val_count} episodes from seed {val_first}")
    bar.close()
    if writer is not None:
        writer.close()
    best = copy.deepcopy(model)
    best.load_state_dict(state["best_state"])
    best.eval().cpu()
    result = RLResult(best, state["best_validation"], state["best_iteration"], state["history"],
                      state["elapsed"], state["iteration"] * steps_per_iter, state["levels"], env_config.n_robots,
                      device_description(device))
    return result


def _collect(env, actor, seeds: list[int], horizon: int, reward_scale: float, gae, initial_net, actor_keys):
    """One full episode per env, sampled from `actor` (not its mean), with GAE advantages; the
    horizon counts as terminal (no bootstrap past T); with `initial_net`, the initial policy's mean
    is stored for the BC term."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = env.rollout(horizon, actor, tensordict=env.reset_with_seeds(seeds), auto_reset=False,
                           break_when_any_done=False)
        for key in (("next", GROUP, "terminated"), ("next", "terminated")):
            data.set(key, data.get(key[:-1] + ("done",)).clone())
        data.set(("next", GROUP, "reward"), data.get(("next", GROUP, "reward")) * reward_scale)
        gae(data)
        if initial_net is not None:
            data.set((GROUP, "init_loc"), initial_net(*(data.get(key) for key in actor_keys))[0])
    return data


def _update(flat, loss_module, net, critic_net, optimizers, config: RLConfig, critic_only: bool, bc: float,
            actor_keys, it: int) -> tuple[dict[str, float], int]:
    """`config.epochs` passes of minibatch PPO over the flattened batch `flat`: the critic every
    minibatch; the actor too unless `critic_only`, every minibatch or, with `actor_full_batch`,
    once per epoch on the summed gradient. Returns the summed losses and the number of updates;
    non-finite losses or weights raise `TrainingDiverged` naming iteration `it`."""
    actor_opt, critic_opt = optimizers
    sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "loss_bc": 0.0}
    updates = 0
    for _ in range(config.epochs):
        order = torch.randperm(flat.shape[0])
        for begin in range(0, flat.shape[0], config.minibatch):
            batch = flat[order[begin:begin + config.minibatch]]
            losses = loss_module(batch)
            loss = losses["loss_critic"]
            if not critic_only:
                loss = loss + losses["loss_objective"] + losses.get("loss_entropy", torch.zeros(()))
                if bc > 0:
                    loc = net(*(batch.get(key) for key in actor_keys))[0]
                    bc_loss = ((loc - batch.get((GROUP, "init_loc"))) ** 2).sum(-1).mean()
                    loss = loss + bc * bc_loss
                    sums["loss_bc"] += float(bc_loss.detach())
            if not torch.isfinite(loss):
                raise TrainingDiverged(f"PPO iteration {it}: the loss is {float(loss.detach())}")
            critic_opt.zero_grad(set_to_none=True)
            if config.actor_full_batch:
                # the actor's gradient is summed over the epoch (one step per epoch); the critic's is per minibatch
                critic_part = losses["loss_critic"]
                actor_part = loss - critic_part
                critic_part.backward(retain_graph=not critic_only)
                if not critic_only:
                    (actor_part * batch.shape[0] / flat.shape[0]).backward()
            else:
                actor_opt.zero_grad(set_to_none=True)
                loss.backward()
            torch.nn.utils.clip_grad_norm_(critic_net.parameters(), config.max_grad_norm)
            critic_opt.step()
            last_minibatch = begin + config.minibatch >= flat.shape[0]
            if not critic_only and (not config.actor_full_batch or last_minibatch):
                torch.nn.utils.clip_grad_norm_(net.parameters(), config.max_grad_norm)
                actor_opt.step()
                actor_opt.zero_grad(set_to_none=True)
            bad = nonfinite_parameters(net) + nonfinite_parameters(critic_net)
            if bad:
                raise TrainingDiverged(f"PPO iteration {it}: non-finite weights in {', '.join(bad)}")
            for key in ("loss_objective", "loss_critic", "loss_entropy"):
                if key in losses.keys():
                    sums[key] += float(losses[key].detach())
            updates += 1
    return sums, updates


def _save_state(path: Path, net, critic_net, optimizers, initial, state: dict) -> None:
    meta = {k: v for k, v in state.items() if k != "best_state"}
    blob = {"actor": net.state_dict(), "critic": critic_net.state_dict(), "actor_optimizer": optimizers[0].state_dict(),
            "critic_optimizer": optimizers[1].state_dict(),
            "initial": initial.state_dict(), "torch_rng": torch.get_rng_state(), "best_state": state["best_state"],
            "meta_json": json.dumps(meta)}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        torch.save(blob, handle)


def _snapshot(model: CoverageGNN) -> dict[str, torch.Tensor]:
    """A copy of `model`'s weights (the best ones so far)."""
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


_CSV_FIELDS = ["iteration", "env_steps", "seconds", "train_final_reward", "validation_final_reward", "loss_objective",
               "loss_critic", "loss_entropy", "loss_bc", "std", "lr", "bc_coef", "collect_s", "update_s",
               "update_samples_per_s"]


def _append_csv(path: Path | None, row: dict, first: bool) -> None:
    if path is None:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = first or not path.exists()
    with open(path, "w" if new else "a", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=_CSV_FIELDS, extrasaction="ignore")
        if new:
            writer.writeheader()
        writer.writerow(row)


def _rewrite_csv(path: Path, history: list[dict]) -> None:
    """The CSV of a resumed run: the rows up to its last saved state (later ones are redone)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=_CSV_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in history:
        writer.writerow(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue().encode())


def learning_curve(history: Sequence[dict], levels: dict, path: Path, title: str) -> None:
    """PNG: validation mean final J vs env steps, with the `levels` (Lloyd, expert) drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = [(row["env_steps"], row["validation_final_reward"]) for row in history
              if row.get("validation_final_reward") not in ("", None)]
    train = [(row["env_steps"], row["train_final_reward"]) for row in history if "train_final_reward" in row]
    fig, axis = plt.subplots(figsize=(7, 4))
    if train:
        axis.plot(*zip(*train), color="0.7", lw=1, label="training episodes (sampled actions)")
    if points:
        axis.plot(*zip(*points), "o-", color="C0", label="validation (mean action)")
    for (name, value), colour in zip(sorted(levels.items()), ("C1", "C2", "C3")):
        axis.axhline(value, ls="--", color=colour, label=f"{name} {value:.1f}")
    axis.set_xlabel("env steps (one step moves all N robots of one env)")
    axis.set_ylabel("mean final J")
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def rl_metadata(env_config: CoverageConfig, result: RLResult, config: RLConfig, command: str,
                initial_checkpoint: str | None, initial_metadata: dict | None, initial_gain: float) -> dict:
    """The checkpoint metadata of an RL model: BC's keys (`imitation.train.checkpoint_metadata`) plus "rl"."""
    seeds_used = [config.first_seed, config.first_seed + result.env_steps // env_config.max_cycles - 1]
    data = {"episodes": result.env_steps // env_config.max_cycles, "seed_ranges": [seeds_used],
            "samples": result.env_steps * env_config.n_robots, "folders": []}
    extra = {
        "action_gain": 1.0,
        "initial_checkpoint": initial_checkpoint,
        "initial_training": (initial_metadata or {}).get("training"),
        "rl": {"algorithm": "PPO (TorchRL ClipPPOLoss, GAE), GNN actor, centralized MLP critic",
               "initial_gain_folded": initial_gain, "validation_seeds": list(config.validation_seeds),
               "levels_on_validation": result.levels,
               "curve": [{k: row[k] for k in ("env_steps", "validation_final_reward")}
                         for row in result.history if row.get("validation_final_reward") not in ("", None)]},
        "selection": f"best mean final J on {config.validation_seeds[1]} validation episodes (seeds from "
                     f"{config.validation_seeds[0]}), checked every {config.eval_every} iterations (the start included)",
    }
    return checkpoint_metadata(env_config.replace(reward_mode="coverage"), data, result, config, command, extra)
