"""Imitation and reinforcement learning of the GNN controller (needs the ``[gnn]`` extra: torch)."""

from coverage_env.extras import require

require("torch")
