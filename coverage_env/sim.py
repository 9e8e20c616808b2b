"""Batched coverage simulator: B environments of N robots stepped together.

Everything that moves robots goes through `CoverageSim`: the PettingZoo env (B = 1), the native
Gymnasium vector env, data generation and evaluation. State lives in plain arrays:

===================  ==================  ==================================================
attribute            shape               meaning
===================  ==================  ==================================================
``positions``        (B, N, 2) float64   robot positions
``steps``            (B,) int64          steps taken since each environment's reset
``density``          (B, nx, ny)         φ of each environment (Σ φ h² = 1)
``tables``           (B, nx, ny + 1, 4)  row tables of φ for the kernel
``means``/``sigmas`` (B, K, 2)/(B, K)    mixture peaks (K = 0 for a user raster)
``moments``          `CellMoments`       cell moments at the current positions
``reward``           (B,) float64        the coverage reward J(p) at the current positions
===================  ==================  ==================================================

`area_offsets()` gives, on demand, each robot's p - g: g is the centroid of V_i ∩ A_i(r) by area
(the uniform density on the domain). It lies towards where the robot's sensed cell is largest,
away from its neighbours and the walls, so -(p - g) points to its free space, as -(p - c) points
to the density it senses. It is an optional GNN input beyond the paper (see
`policies.gnn.GNNConfig.area_offsets`); `area_offsets(positions, domain, r)` computes it for any
stack of configurations.

Each environment owns a `numpy.random.Generator`; resetting environment b with seed s draws its
density and start from ``default_rng(s)`` alone, so results do not depend on the batch size.

Nothing invalid is ever scored: `step` refuses actions that are not finite (naming the environment
and robot) and environments never reset, and a J that is not finite raises `FloatingPointError`.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from coverage_env.config import CoverageConfig
from coverage_env.density import GaussianMixture, normalize, row_tables
from coverage_env.domain import Domain
from coverage_env.geometry import CellMoments, cell_moments, edge_list
from coverage_env.oracle import Oracle

_START_ATTEMPTS = 1000
_AREA_CHUNK = 65536  # configurations per kernel call of `area_offsets` (bounds its memory)


class CoverageSim:
    """B coverage environments of one `CoverageConfig`, stepped together."""

    def __init__(self, config: CoverageConfig | None = None, n_envs: int = 1, **config_fields: Any) -> None:
        if config is None:
            config = CoverageConfig.from_kwargs(**config_fields)
        elif config_fields:
            config = config.replace(**config_fields)
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs={n_envs!r}: must be an integer >= 1")
        self.config = config
        self.n_envs = int(n_envs)
        self.domain = Domain.from_config(config)
        n, b = config.n_robots, self.n_envs
        nx, ny = self.domain.shape
        self.edge_scale = config.edge_scale if config.edge_scale is not None else math.sqrt(n / self.domain.area)
        self.positions = np.zeros((b, n, 2))
        self.steps = np.zeros(b, dtype=np.int64)
        self.density = np.zeros((b, nx, ny))
        self.tables = np.zeros((b, nx, ny + 1, 4))
        k = config.n_peaks if config.density is None else 0
        self.means = np.zeros((b, k, 2))
        self.sigmas = np.zeros((b, k))
        self.weights = np.zeros((b, k))
        self.rngs = [np.random.default_rng() for _ in range(b)]
        self.fixed_density = None if config.density is None else normalize(config.density, self.domain)
        x0, y0, x1, y1 = self.domain.bounds
        self._feature_bounds = (
            np.array([-(x1 - x0), -(y1 - y0), 0.0], dtype=np.float32),
            np.array([x1 - x0, y1 - y0, 1.0], dtype=np.float32),
        )
        self.moments: CellMoments | None = None
        self._area_tables: np.ndarray | None = None
        self.reward = np.zeros(b)
        self.previous_reward = np.zeros(b)
        self.started = np.zeros(b, dtype=bool)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        positions: np.ndarray | None = None,
        env_indices: Sequence[int] | None = None,
    ) -> None:
        """Start new episodes in the environments `env_indices` (default: all).

        Args:
            seeds: one seed (or None, keep drawing from the environment's generator) per reset
                environment.
            positions: optional (len(env_indices), N, 2) start positions, validated to lie in the
                domain; default: the clustered random start of the config.
        """
        indices = np.arange(self.n_envs) if env_indices is None else np.asarray(env_indices, dtype=np.int64)
        if seeds is None:
            seeds = [None] * len(indices)
        if len(seeds) != len(indices):
            raise ValueError(f"got {len(seeds)} seeds for {len(indices)} environments")
        if positions is not None:
            positions = self.validate_positions(positions, len(indices))
        for slot, (b, seed) in enumerate(zip(indices, seeds)):
            if seed is not None:
                self.rngs[b] = np.random.default_rng(seed)
            rng = self.rngs[b]
            if self.fixed_density is None:
                mixture = GaussianMixture.random(self.domain, self.config.n_peaks, self.config.sigma_range, rng)
                self.means[b], self.sigmas[b], self.weights[b] = mixture.means, mixture.sigmas, mixture.weights
                self.density[b] = mixture.rasterize(self.domain)
            else:
                self.density[b] = self.fixed_density
            self.tables[b] = row_tables(self.density[b], self.domain)
            self.positions[b] = self._clustered_start(rng) if positions is None else positions[slot]
            self.steps[b] = 0
        self.started[indices] = True
        self._update(indices)
        self.previous_reward[indices] = self.reward[indices]

    def validate_positions(self, positions: Any, count: int) -> np.ndarray:
        """(count, N, 2) float64 copy of `positions`, or `ValueError` saying what is wrong."""
        n = self.config.n_robots
        array = np.asarray(positions, dtype=np.float64)
        if array.shape == (n, 2) and count == 1:
            array = array[None]
        if array.shape != (count, n, 2):
            expected = f"({count}, {n}, 2)" + (f" or ({n}, 2)" if count == 1 else "")
            raise ValueError(f"positions of {count} environment(s) must have shape {expected}, got {np.shape(positions)}")
        if not np.all(np.isfinite(array)):
            raise ValueError("positions contain NaN or inf")
        outside = ~self.domain.contains(array)
        if outside.any():
            env, robot = np.argwhere(outside)[0]
            raise ValueError(f"position of robot_{robot} {array[env, robot].tolist()} lies outside the domain")
        return array.copy()

    def _clustered_start(self, rng: np.random.Generator) -> np.ndarray:
        """N robots uniform in a disk of radius `init_spread` around a centre uniform in the domain
        (moved inwards so the disk fits where the domain is wide enough). The whole cluster is
        redrawn until every robot lies inside the domain; when `_START_ATTEMPTS` draws all fail (a
        team so large that nearly every draw has a robot outside), the last centre is kept and
        only the robots outside it are redrawn."""
        n, spread = self.config.n_robots, self.config.init_spread
        x0, y0, x1, y1 = self.domain.bounds
        for _ in range(_START_ATTEMPTS):
            centre = self.domain.sample(rng, 1)[0]
            centre[0] = np.clip(centre[0], x0 + min(spread, (x1 - x0) / 2), x1 - min(spread, (x1 - x0) / 2))
            centre[1] = np.clip(centre[1], y0 + min(spread, (y1 - y0) / 2), y1 - min(spread, (y1 - y0) / 2))
            start = centre + _disk_points(rng, n, spread)
            inside = self.domain.contains(start)
            if inside.all():
                return start
        for _ in range(_START_ATTEMPTS):
            outside = np.flatnonzero(~inside)
            start[outside] = centre + _disk_points(rng, len(outside), spread)
            inside = self.domain.contains(start)
            if inside.all():
                return start
        raise RuntimeError(
            f"could not place {n} robots in the domain within init_spread={spread} of the centre {centre.tolist()}"
        )

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> np.ndarray:
        """Move every robot by its action (B, N, 2), scaled down to `max_speed` if longer.

        Robots stop at the domain's boundary (at walls, for non-convex domains). Returns the
        rewards (B,) of `config.reward_mode`. Raises `ValueError` for actions of another shape or
        not finite, and `RuntimeError` if an environment was never reset; the state is then
        left untouched.
        """
        if not self.started.all():
            raise RuntimeError(f"step() before reset() of environment(s) {np.flatnonzero(~self.started).tolist()}")
        actions = clip_speed(self.validate_actions(actions), self.config.max_speed)
        self.positions = self.constrain_motion(self.positions, self.positions + actions)
        self.steps += 1
        self.previous_reward = self.reward.copy()
        self._update(np.arange(self.n_envs))
        return self.rewards()

    def validate_actions(self, actions: Any) -> np.ndarray:
        """(B, N, 2) float64 `actions`, or `ValueError` naming the first bad environment and robot."""
        expected = (self.n_envs, self.config.n_robots, 2)
        try:
            array = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be numbers of shape {expected}, got {type(actions).__name__}") from None
        if array.shape != expected:
            raise ValueError(f"actions must have shape {expected} (environments, robots, 2), got {array.shape}")
        bad = ~np.isfinite(array).all(axis=-1)
        if bad.any():
            env, robot = np.argwhere(bad)[0]
            raise ValueError(f"action of robot_{robot} in environment {env} is not finite: {array[env, robot].tolist()}")
        return array

    def constrain_motion(self, start: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Where robots moving in straight lines from `start` to `target` end up inside the domain."""
        x0, y0, x1, y1 = self.domain.bounds
        clipped = np.minimum(np.maximum(target, (x0, y0)), (x1, y1))
        if self.domain.is_box:
            return clipped
        samples = max(2, int(np.ceil(4 * self.config.max_speed / self.domain.resolution)) + 1)
        fractions = np.linspace(0.0, 1.0, samples)
        path = start[..., None, :] + fractions[:, None] * (clipped - start)[..., None, :]
        inside = self.domain.contains(path)
        blocked = ~inside
        first_out = np.where(blocked.any(axis=-1), blocked.argmax(axis=-1), samples)
        last_in = np.maximum(first_out - 1, 0)
        return np.take_along_axis(path, last_in[..., None, None], axis=-2)[..., 0, :]

    def _update(self, indices: np.ndarray) -> None:
        radius = self.config.sensing_radius
        origin, h = self.domain.origin, self.domain.resolution
        if len(indices) == self.n_envs:
            self.moments = cell_moments(self.positions, self.tables, origin, h, radius)
        else:
            fresh = cell_moments(self.positions[indices], self.tables, origin, h, radius, slots=indices)
            if self.moments is None:
                self.moments = cell_moments(self.positions, self.tables, origin, h, radius)
            for name in fresh.__dataclass_fields__:
                getattr(self.moments, name)[indices] = getattr(fresh, name)
        reward = self.moments.reward
        broken = ~np.isfinite(reward)
        if broken.any():
            raise FloatingPointError(f"coverage J is not finite in environment(s) {np.flatnonzero(broken).tolist()}")
        self.reward = reward

    # ------------------------------------------------------------- read-outs
    def rewards(self) -> np.ndarray:
        """(B,) the reward of `config.reward_mode` for the last transition."""
        if self.config.reward_mode == "delta":
            return self.reward - self.previous_reward
        return self.reward.copy()

    def features(self) -> np.ndarray:
        """(B, N, 3) float32 node features [p - c(r), m(r)], clipped to `feature_bounds`."""
        low, high = self._feature_bounds
        feats = np.empty(self.positions.shape[:2] + (3,), dtype=np.float32)
        np.subtract(self.positions, self.moments.centroid, out=feats[..., :2], casting="same_kind")
        feats[..., 2] = self.moments.mass
        return np.clip(feats, low, high, out=feats)

    def area_offsets(self) -> np.ndarray:
        """(B, N, 2) float32 p - g(r), g the area centroid of V_i ∩ A_i(r) (see the module doc)."""
        if self._area_tables is None:
            self._area_tables = area_tables(self.domain)
        return area_offsets(self.positions, self.domain, self.config.sensing_radius, self._area_tables)

    def feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of one robot's features: |p - c| within the domain's extent, m in [0, 1]."""
        low, high = self._feature_bounds
        return low.copy(), high.copy()

    def truncated(self) -> np.ndarray:
        """(B,) bool: the episode has reached `max_cycles`."""
        return self.steps >= self.config.max_cycles

    def peaks_covered(self) -> np.ndarray:
        """(B,) fraction of mixture means within `sensing_radius` of some robot (NaN for a user raster)."""
        if self.means.shape[1] == 0:
            return np.full(self.n_envs, np.nan)
        return self.peaks_sensed().mean(axis=-1)

    def peaks_sensed(self) -> np.ndarray:
        """(B, K) bool: whether each mixture mean is within `sensing_radius` of some robot."""
        return peaks_sensed(self.means, self.positions, self.config.sensing_radius)

    def graph(self, env_index: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Voronoi-neighbour graph of one environment: edge index (2, E) with both directions,
        and weights C·||p_i - p_j|| (E,) with C = `edge_scale`."""
        return edge_list(self.moments.adjacency[env_index], self.positions[env_index], self.edge_scale)

    def oracle(self, env_index: int = 0) -> Oracle:
        """Privileged information (density, domain, mixture) of one environment's episode."""
        mixture = None
        if self.means.shape[1]:
            b = env_index
            mixture = GaussianMixture(self.means[b].copy(), self.sigmas[b].copy(), self.weights[b].copy())
        density = self.density[env_index].copy()
        tables = self.tables[env_index].copy()
        density.flags.writeable = False
        tables.flags.writeable = False
        return Oracle(density, self.domain, mixture, tables)


def _disk_points(rng: np.random.Generator, count: int, radius: float) -> np.ndarray:
    """(count, 2) offsets uniform in the disk of `radius` around the origin."""
    distance = radius * np.sqrt(rng.random(count))
    angle = rng.uniform(0.0, 2.0 * np.pi, count)
    return np.stack([distance * np.cos(angle), distance * np.sin(angle)], axis=-1)


def peaks_sensed(means: np.ndarray, positions: np.ndarray, sensing_radius: float) -> np.ndarray:
    """(..., K) bool: whether each of the means (..., K, 2) is within `sensing_radius` of one of the
    robots (..., N, 2) (leading axes broadcast)."""
    gaps = np.linalg.norm(means[..., :, None, :] - positions[..., None, :, :], axis=-1)
    return gaps.min(axis=-1) <= sensing_radius


def area_tables(domain: Domain) -> np.ndarray:
    """(1, nx, ny + 1, 4) row tables of the uniform density on `domain`, for `area_offsets`."""
    return row_tables(normalize(domain.mask.astype(np.float64), domain), domain)[None]


def area_offsets(positions: np.ndarray, domain: Domain, sensing_radius: float,
                 tables: np.ndarray | None = None) -> np.ndarray:
    """(..., N, 2) float32 p - g for configurations (..., N, 2) of N robots in `domain`, where g is
    the centroid by area of robot i's Voronoi cell ∩ its sensing disk of radius `sensing_radius`.
    `tables`: `area_tables(domain)`, if the caller keeps them (built here otherwise)."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-1] != 2:
        raise ValueError(f"area_offsets: positions must be (..., N, 2), got {positions.shape}")
    flat = positions.reshape(-1, *positions.shape[-2:])
    tables = area_tables(domain) if tables is None else tables
    offsets = np.empty(flat.shape, dtype=np.float32)
    for begin in range(0, len(flat), _AREA_CHUNK):
        chunk = flat[begin : begin + _AREA_CHUNK]
        moments = cell_moments(chunk, tables, domain.origin, domain.resolution, sensing_radius, graph=False)
        offsets[begin : begin + len(chunk)] = chunk - moments.centroid
    return offsets.reshape(positions.shape)


def clip_speed(actions: np.ndarray, max_speed: float) -> np.ndarray:
    """Scale each finite action (..., 2) down to norm `max_speed` where it is longer (also where
    its norm overflows float64: such an action is first divided by its largest component)."""
    with np.errstate(over="ignore"):
        norms = np.hypot(actions[..., 0], actions[..., 1])
    overflow = np.isinf(norms)
    if overflow.any():
        largest = np.abs(actions[overflow]).max(axis=-1, keepdims=True)
        actions = actions.copy()
        actions[overflow] /= largest
        norms[overflow] = np.hypot(actions[overflow][..., 0], actions[overflow][..., 1])
    scale = np.minimum(1.0, max_speed / np.maximum(norms, 1e-300))
    return actions * scale[..., None]
