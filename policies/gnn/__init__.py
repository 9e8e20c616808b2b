"""The paper's decentralized GNN coverage controller (Gosrich et al., ICRA 2022, Sec. IV).

Architecture (`CoverageGNN`, every hyperparameter in `GNNConfig`)::

    x  (B, N, 3) = [p_i - c_i(r), m_i(r)]           node features (the env's observations)
    z0 = x * [offset_scale, offset_scale, mass_scale]   fixed input scaling (see `GNNConfig`)
    z_l = σ( Σ_{k=0..K} S^k z_{l-1} H_{l,k} + b_l ),  l = 1..L     graph convolutions
    u_i = MLP(z_{L,i}) : width -> mlp_hidden -> 2    per-node decoder (σ between the two layers)

with the graph shift operator S_ij = C ||p_i - p_j|| on Voronoi (Delaunay) edges and 0 elsewhere
(`shift_operator`). H_{1,k} is 3 x width, H_{l,k} (l > 1) is width x width. S^k z is computed by
k repeated products S (S (... z)); S^k itself is never formed. An order-K filter mixes in the
K-hop neighbourhood, so a node's output depends on its K·L-hop neighbourhood only; K = 0 is a
per-robot network (no communication). `communication=False` (constructor, `forward(...,
communication=False)` or `GNNPolicy.set_communication(False)`) sets S = 0: the paper's
communication ablation, which a K > 0 model can be evaluated under.

Beyond the paper, ``GNNConfig(perception="cnn")`` puts a per-robot CNN (`MapEncoder`) over each
robot's map observation (LPAC's perception input, ``obs_mode="maps"``) in front of the graph
filters: its outputs are appended to x, the first layer's input, so the graph filters carry what the
robots perceive (LPAC's perception-action-communication loop with the paper's filters).

Also beyond the paper, ``GNNConfig(area_offsets=True)`` appends p_i - g_i to the input, x (B, N, 5) =
[p - c, m, p - g], g_i the centroid by area of V_i ∩ A_i(r) (`coverage_env.sim.area_offsets`):
g - p points to the robot's free space (away from its neighbours and the walls), which [p - c, m]
cannot tell wherever the robot senses no density (there c = p and m = 0).

`GNNPolicy` computes its actions in float64 with every product taken graph by graph
(``CoverageGNN.forward(..., per_graph=True)``), on a float64 copy of the weights it keeps. A
robot's action then depends on its own graph's state only: not on how many graphs are batched with
it (`act_batch` over 1 or 100 environments), nor on torch's thread count, and the PettingZoo path
(`act`) and the batched path (`act_batch`) give bit-identical actions for the same state. Training
(`imitation.train`) uses the default float32 forward, whose fused products over the flattened
batch are faster.

Public API
==========
=============================================  ====================================================
`GNNConfig`                                    architecture hyperparameters; `to_dict`/`from_dict`
`CoverageGNN(config=None, communication=True)` the torch module; `forward(x, S, communication=None,
                                               per_graph=False)`
`shift_operator(adjacency, positions, C)`      S from the whole graph (B, N, N) (centralized view)
`shift_operator_from_neighbours(...)`          S built row by row from each robot's own neighbour
                                               list and displacements (decentralized view)
`GNNPolicy(model, communication=True)`         the policy protocol: `reset(env)`, `act(obs, infos)`,
                                               `reset_batch(sim)`, `act_batch(sim)` or
                                               `act_batch(features, adjacency, positions)`,
                                               `set_communication(flag)`, `copy(...)`,
                                               `from_checkpoint(path)`, `pretrained(name)`
`save_checkpoint(path, model, metadata)`       one ``.pt`` file (see below)
`load_checkpoint(path, expected_config=None)`  -> (model, metadata); `ValueError` on any mismatch
`available_checkpoints(directory=None)`        names of the shipped checkpoints
`CHECKPOINT_DIR`                               where `pretrained` looks (``policies/checkpoints``)
=============================================  ====================================================

The checkpoint format is the docstring of `policies.gnn.checkpoint`.
"""

from policies.gnn.checkpoint import (
                                     CHECKPOINT_DIR,
                                     CHECKPOINT_FORMAT,
                                     RESERVED_METADATA,
                                     available_checkpoints,
                                     load_checkpoint,
                                     save_checkpoint,
)
from policies.gnn.config import ACTIVATIONS, GNNConfig
from policies.gnn.model import (
                                     CoverageGNN,
                                     GraphFilter,
                                     shift_operator,
                                     shift_operator_from_neighbours,
)
from policies.gnn.perception import MapEncoder
from policies.gnn.policy import GNNPolicy

__all__ = [
    "ACTIVATIONS",
    "CHECKPOINT_DIR",
    "CHECKPOINT_FORMAT",
    "CoverageGNN",
    "GNNConfig",
    "GNNPolicy",
    "GraphFilter",
    "MapEncoder",
    "RESERVED_METADATA",
    "available_checkpoints",
    "load_checkpoint",
    "save_checkpoint",
    "shift_operator",
    "shift_operator_from_neighbours",
]
