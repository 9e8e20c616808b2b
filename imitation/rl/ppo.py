"""The PPO loop of the GNN controller on the batched TorchRL env: MAPPO from scratch, or fine-tuning of an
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
* Every iteration resets all B envs to episodes of consecutive seeds (``first_seed + i·B + b``,
  going round `coverage_env.seeds.RL_TRAINING`: `RLConfig.training_seeds`)
  and collects one full episode each (B·T steps); the mean final J of a fixed validation set
  (deterministic mean policy, `validation_seeds`) is measured every `eval_every` iterations and the
  best model by it is kept (selection on validation seeds only).

Outputs: a checkpoint (`policies.gnn.save_checkpoint`, the metadata of
`imitation.provenance.checkpoint_metadata` plus ``"rl"``), a CSV log, TensorBoard if asked, a
learning curve PNG, and a state file (atomic writes every `state_every` iterations) from which a
killed run resumes (`resume=True`) where its last state was written. The state file records what
the run is (`run_record`: its RLConfig, env config, architecture, initial weights' sha256, initial
gain, edge radius); a resume whose record differs in anything but the budget (`BUDGET`) is refused
naming the fields, as is a state file that cannot be read (`read_state`). A NaN or inf loss or
weight raises `imitation.train.TrainingDiverged`. Models with perception are refused: the TorchRL
env gives no map observations.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from coverage_env.config import CoverageConfig
from imitation.device import device_description, resolve_device
from imitation.rl.config import RLConfig
from imitation.rl.networks import GROUP, GNNActorNet, actor_and_critic, fold_gain
from imitation.rl.records import (
    append_csv,
    first_line,
    learning_curve,
    read_state,
    rewrite_csv,
    run_record,
    save_state,
    snapshot,
)
from imitation.train import TrainingDiverged, final_reward, nonfinite_parameters, tensorboard_writer
from policies.gnn import CoverageGNN, GNNPolicy
from policies.gnn.policy import relative_shift_scale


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
    edge_radius: float | None = None,
    device: str | torch.device = "cpu",
) -> RLResult:
    """PPO on `model` (a `CoverageGNN`, trained or freshly initialised; see the module doc).

    `initial_gain` is folded into the model first (1 leaves it). `edge_radius` is the model's
    (a checkpoint's ``metadata["edge_radius"]``): its actor and its validation use the edge
    constant `GNNPolicy` deploys it with. `levels` ({"Lloyd": J, "Expert": J} on the validation
    set) are drawn on the learning curve and stored in the result; Lloyd's is computed here when
    not given. With `resume`, a state file at `state_path` is continued if its record
    (`run_record`) is this run's up to the budget, else refused (`read_state`). Returns the best
    model by validation final J (the initial model included), on the CPU. A model with perception
    raises `ValueError` before any work.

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
    record = run_record(model, env_config, config, initial_gain, edge_radius)
    saved = read_state(Path(state_path), record) if resume and state_path is not None and Path(state_path).is_file() \
        else None
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    shift_scale = relative_shift_scale(model.config.shift_scale, edge_radius, env_config)
    env_config = env_config.replace(reward_mode=config.reward_mode, reward_scale=1.0)  # RLConfig.reward_scale scales
    env = CoverageTorchRLEnv(env_config, num_envs=config.num_envs, area_offsets=model.config.area_offsets,
                             robot_rewards=config.credit == "robot", group=GROUP, device=device)
    model = fold_gain(model, initial_gain) if initial_gain != 1.0 else copy.deepcopy(model)
    model.train()
    initial = copy.deepcopy(model).requires_grad_(False)
    net, actor, critic_net, critic = actor_and_critic(model, env, config, shift_scale)
    loss_module = ClipPPOLoss(actor, critic, clip_epsilon=config.clip_epsilon, entropy_bonus=config.entropy_coef > 0,
                              entropy_coeff=config.entropy_coef, critic_coeff=config.critic_coef,
                              loss_critic_type="l2", normalize_advantage=True, functional=False)
    loss_module.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), value=(GROUP, "state_value"),
                         sample_log_prob=(GROUP, "sample_log_prob"), done=(GROUP, "done"),
                         terminated=(GROUP, "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.lmbda)
    gae = loss_module.value_estimator
    actor_keys = actor.module[0].in_keys
    initial_net = GNNActorNet(initial, env.max_speed, 1.0, shift_scale)
    loss_module.to(device)  # the actor, the critic and GAE's buffers
    initial_net.to(device)
    actor_opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    critic_opt = torch.optim.Adam(critic_net.parameters(), lr=config.critic_lr)

    val_first, val_count = config.validation_seeds
    val_seeds = list(range(val_first, val_first + val_count))
    state = {"iteration": 0, "elapsed": 0.0, "history": [], "best_validation": -math.inf, "best_iteration": -1,
             "best_state": None, "levels": dict(levels or {})}
    if saved is not None:
        try:
            net.load_state_dict(saved["actor"])
            critic_net.load_state_dict(saved["critic"])
            actor_opt.load_state_dict(saved["actor_optimizer"])
            critic_opt.load_state_dict(saved["critic_optimizer"])
            initial.load_state_dict(saved["initial"])
            torch.set_rng_state(saved["torch_rng"])
        except (RuntimeError, ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{state_path}: the state file's tensors do not fit this run: "
                             f"{first_line(error)}; delete it to start over") from None
        state.update(saved["meta"])
        state["best_state"] = saved["best_state"]
        if log_csv is not None:
            rewrite_csv(Path(log_csv), state["history"])
    if not state["levels"].get("Lloyd"):
        from policies import LloydPolicy

        state["levels"]["Lloyd"] = final_reward(LloydPolicy(), env_config, val_seeds)
    writer = tensorboard_writer(tensorboard)

    deployed = GNNPolicy(model, action_gain=1.0, edge_radius=edge_radius)  # follows the training weights

    def validate() -> float:
        return final_reward(deployed, env_config, val_seeds)

    if state["best_state"] is None:  # the starting model is a candidate too
        score = validate()
        state["best_validation"], state["best_iteration"] = score, 0
        state["best_state"] = snapshot(model)
        state["history"].append({"iteration": 0, "env_steps": 0, "seconds": 0.0, "validation_final_reward": score})
        append_csv(log_csv, state["history"][-1], first=True)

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
        seeds = [seed for part in config.training_seeds(config.num_envs, it * config.num_envs) for seed in part]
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
                state["best_state"] = snapshot(model)
        state["history"].append(row)
        append_csv(log_csv, row, first=False)
        if writer is not None:
            for key, value in row.items():
                if isinstance(value, (int, float)) and key != "iteration":
                    writer.add_scalar(key, value, row["env_steps"])
        bar.update(1)
        bar.set_postfix(J=f"{row['train_final_reward']:.1f}", best=f"{state['best_validation']:.1f}")
        state["elapsed"] = time.perf_counter() - started
        if state_path is not None and ((it + 1) % config.state_every == 0 or last):
            save_state(Path(state_path), net, critic_net, (actor_opt, critic_opt), initial, state, record)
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
        done = data.get(("next", "done"))  # per environment; GAE reads the flags per robot
        per_robot = done.unsqueeze(-1).expand(data.get_item_shape(("next", GROUP, "reward")))
        data.set(("next", "terminated"), done.clone())
        for key in ("done", "terminated"):
            data.set(("next", GROUP, key), per_robot.clone())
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
