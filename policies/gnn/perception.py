"""`MapEncoder`: the per-robot CNN that turns LPAC's map observations into node features.

Input: each robot's ``obs_mode="maps"`` observation (C, S, S) (`coverage_env.sim.CoverageSim.
map_observations`: its explored map, the neighbours' relative positions in two channels, the
boundary). ``cnn_layers`` convolutions of kernel 3, stride 2 and padding 1 halve the side each
time (channels ``cnn_channels``, then twice that), each followed by σ; the last feature map is
flattened and a linear layer with σ gives ``cnn_features`` numbers per robot. The same weights
serve every robot (parameter sharing), and a robot's output depends on its own maps only.
"""

from __future__ import annotations

from coverage_env.extras import require
from policies.gnn.config import ACTIVATIONS, GNNConfig

torch = require("torch")
nn = torch.nn


class MapEncoder(nn.Module):
    """(B, N, C, S, S) maps -> (B, N, cnn_features), C = ``config.map_channels``,
    S = ``config.map_size``; see the module doc."""

    def __init__(self, config: GNNConfig) -> None:
        super().__init__()
        self.config = config
        layers: list[nn.Module] = []
        channels, side = config.map_channels, config.map_size
        for layer in range(config.cnn_layers):
            out = config.cnn_channels * (1 if layer == 0 else 2)
            layers += [nn.Conv2d(channels, out, kernel_size=3, stride=2, padding=1), ACTIVATIONS[config.activation]()]
            channels, side = out, (side + 1) // 2
        self.convolutions = nn.Sequential(*layers)
        self.project = nn.Sequential(nn.Linear(channels * side * side, config.cnn_features),
                                     ACTIVATIONS[config.activation]())

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        config = self.config
        expected = (config.map_channels, config.map_size, config.map_size)
        if maps.dim() != 5 or tuple(maps.shape[2:]) != expected:
            raise ValueError(f"maps must be (B, N, {', '.join(map(str, expected))}), got {tuple(maps.shape)}")
        batch, robots = maps.shape[:2]
        z = self.convolutions(maps.reshape(batch * robots, *expected))
        return self.project(z.flatten(1)).reshape(batch, robots, -1)
