"""`RLConfig`: the hyperparameters of `imitation.rl.train_ppo`, each an option of
``python -m imitation rl``."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from coverage_env.config import check_fields, is_int, is_real
from coverage_env.cli import fraction, nonnegative_float, nonnegative_int, positive_float, positive_int
from coverage_env.seeds import RL_TRAINING, VALIDATION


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
    per robot. Lower variance, but biased (see imitation.rl.ppo's docstring)."""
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
    """Training episodes use seeds first_seed, first_seed + 1, ... (B per iteration), going round
    `coverage_env.seeds.RL_TRAINING` (which must hold `first_seed`): a long budget revisits training
    episodes, never another role's (`training_seeds`)."""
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
        positive = (lambda v: is_int(v) and v >= 1, "must be an integer >= 1")
        finite = (lambda v: is_real(v) and 0 < v < math.inf, "must be a finite number > 0")
        fraction = (lambda v: is_real(v) and 0 < v <= 1, "must be in (0, 1]")
        check_fields(self, {
            "num_envs": positive, "iterations": positive, "epochs": positive, "minibatch": positive,
            "lr": finite, "critic_lr": finite, "gamma": fraction,
            "lmbda": (lambda v: is_real(v) and 0 <= v <= 1, "must be in [0, 1]"),
            "clip_epsilon": (lambda v: is_real(v) and v > 0, "must be > 0"), "init_std": finite,
            "reward_scale": finite, "bc_coef": (lambda v: is_real(v) and 0 <= v < math.inf, "must be a finite number >= 0"),
            "bc_decay": fraction, "eval_every": positive, "state_every": positive,
            "reward_mode": (lambda v: v in ("delta", "coverage"), "must be 'delta' or 'coverage'"),
            "credit": (lambda v: v in ("team", "robot"), "must be 'team' or 'robot'"),
            "minutes": (lambda v: v is None or (is_real(v) and 0 < v < math.inf), "must be None or a finite number > 0"),
            "first_seed": (lambda v: is_int(v) and RL_TRAINING.first <= v < RL_TRAINING.first + RL_TRAINING.size,
                           f"must be one of the {RL_TRAINING.name} seeds {RL_TRAINING.first}.."
                           f"{RL_TRAINING.first + RL_TRAINING.size - 1}"),
        })
        self.validation_seeds = tuple(int(v) for v in self.validation_seeds)

    def training_seeds(self, episodes: int, skip: int = 0) -> list[range]:
        """The seed ranges of `episodes` training episodes after the first `skip` (iteration i's B
        are ``training_seeds(B, i·B)``; a whole budget's ``training_seeds(B·iterations)``)."""
        return RL_TRAINING.cycle(self.first_seed, episodes, skip)
