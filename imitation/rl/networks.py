"""The actor and the critic of `imitation.rl.train_ppo`: the GNN behind a Gaussian over the
speed-limited actions, and the centralized MLP over the global state."""

from __future__ import annotations

import copy
import math
from typing import Any

import torch
from torch import nn

from coverage_env.torchrl_env import GROUP
from imitation.rl.config import RLConfig
from policies.gnn import CoverageGNN, shift_operator



def limit_speed(mu: torch.Tensor, max_speed: float) -> torch.Tensor:
    """μ scaled down to norm `max_speed` where longer: the speed law (`coverage_env.sim.limit_speed`) in torch."""
    norm = torch.linalg.vector_norm(mu, dim=-1, keepdim=True)
    return mu * torch.clamp(max_speed / norm.clamp_min(1e-12), max=1.0)


class GNNActorNet(nn.Module):
    """CoverageGNN -> (loc, scale) of the Gaussian over every robot's action; any leading dims.
    `shift_scale` is the shift-operator constant of the env it acts on (default: the model's own C; see
    `policies.gnn.policy.relative_shift_scale`)."""

    def __init__(self, model: CoverageGNN, max_speed: float, init_std: float, shift_scale: float | None = None) -> None:
        super().__init__()
        self.gnn = model
        self.max_speed = float(max_speed)
        self.shift_scale = model.config.shift_scale if shift_scale is None else float(shift_scale)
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
        shift = shift_operator(adjacency.reshape(-1, n, n), positions.reshape(-1, n, 2), self.shift_scale, x.dtype)
        loc = limit_speed(self.gnn(x, shift), self.max_speed).reshape(*lead, n, 2)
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


def actor_and_critic(model: CoverageGNN, env: Any, config: RLConfig, shift_scale: float):
    from tensordict.nn import TensorDictModule
    from torchrl.modules import IndependentNormal, ProbabilisticActor

    keys = [(GROUP, "observation")] + ([(GROUP, "area_offsets")] if model.config.area_offsets else [])
    keys += ["adjacency", "positions"]
    net = GNNActorNet(model, env.max_speed, config.init_std, shift_scale)
    module = TensorDictModule(net, in_keys=keys, out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    actor = ProbabilisticActor(module, in_keys=[(GROUP, "loc"), (GROUP, "scale")], out_keys=[(GROUP, "action")],
                               distribution_class=IndependentNormal, return_log_prob=True,
                               log_prob_key=(GROUP, "sample_log_prob"))
    critic_net = StateCritic(env.state_size, env.n_robots, config.critic_hidden, per_robot=config.credit == "robot")
    critic = TensorDictModule(critic_net, in_keys=["state"], out_keys=[(GROUP, "state_value")])
    return net, actor, critic_net, critic
