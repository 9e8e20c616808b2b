"""Batched coverage simulator: B environments of N robots stepped together.

Everything that moves robots goes through `CoverageSim`: the PettingZoo env (B = 1), the native
Gymnasium vector env, data generation and evaluation. State lives in plain arrays:

===================  ==================  ==================================================
attribute            shape               meaning
===================  ==================  ==================================================
``positions``        (B, N, 2) float64   robot positions
``steps``            (B,) int64          steps taken since each environment's reset
``density``          (B, nx, ny)         φ of each environment (Σ φ h² = 1)
``tables``           (B, *table_shape)   row tables of φ for the kernel (`density.row_tables`)
``pixel_sums``       (B, nx+1, ny+1)     summed-area tables of φ for the map observations
                                         (`density.pixel_sums`); None unless ``memory``
``means``/``sigmas`` (B, K, 2)/(B, K)    mixture peaks (K = 0 for a user raster)
``moments``          `CellMoments`       cell moments at the current positions
``reward``           (B,) float64        the coverage reward J(p) at the current positions
``estimates``        (B, N, 2) float64   the positions the robots observe with
``observed``         `CellMoments`       cell moments at the estimates
===================  ==================  ==================================================

Position noise (``position_noise`` σ > 0): `reset` and every step draw each robot's estimate p̂ =
p + N(0, σ² I) from the environment's generator, clipped to the domain's bounding box, after the
move; one estimate per robot and step, used by the robot itself and by the neighbours it tells.
Every read-out a robot observes is computed at the estimates: `features` (and ``map_moments``),
`observed` (the graph, cut at ``comm_radius`` by the estimated distances), `graph`,
`map_observations` and `area_offsets`. The truth stays with the world: motion, sensing (the
explored maps mark the window where the robot is), ``moments`` and the reward, and the
references' goals (`true_map_moments`, `union_map_moments`). With σ = 0 `estimates` is
`positions` and `observed` is ``moments``: nothing is drawn or computed twice.

With ``comm_radius`` finite, ``moments.adjacency`` (and ``observed.adjacency``) keeps only the
Voronoi neighbours closer than it, so every reader of the graph (`graph`, the envs' infos and dict
observations, GNN inputs) sees the communication-limited graph. With ``sensor="square"`` the
sensed cell is V_i ∩ the square of side ``sensor_size`` centred on p_i.

Explored maps (``memory=True``, CoverageControl's robot maps). Each robot's explored set is kept
per raster row as a sorted list of pixel runs [start, stop):

=======================  =====================  =================================================
``explored``             (B, N, nx, K, 2) int   each robot's explored runs (K grows when needed)
``explored_counts``      (B, N, nx) int         runs used per row
``union_explored``       (B, 1, nx, K', 2) int  the union of the team's sets (CentralizedCVT)
``union_counts``         (B, 1, nx) int
``map_moments``          (mass, centroid)       (B, N), (B, N, 2): each robot's local Voronoi
                                                cell on its own explored map (the features)
=======================  =====================  =================================================

A robot's explored map is φ on its set and ``unknown_importance`` x max φ elsewhere: an explored
pixel's value is the true density there, so the map is never stored, only the set. Sensing marks
CoverageControl's window (`coverage_env.geometry.window_bounds`) at reset and after every step.
`explored_map` / `explored_mask` give dense rasters on demand; `state_bytes` the memory per env.

`area_offsets()` gives, on demand, each robot's p - g: g is the centroid of V_i ∩ A_i(r) by area
(the uniform density on the domain). It lies towards where the robot's sensed cell is largest,
away from its neighbours and the walls, so -(p - g) points to its free space, as -(p - c) points
to the density it senses. It is an optional GNN input beyond the paper (see
`policies.gnn.GNNConfig.area_offsets`); `area_offsets(positions)` computes it for any stack of
configurations of the sim's config (its domain and sensor), `area_offsets(positions, domain, r)`
for a disk (or, with ``square=True``, a square) of any size.

Each environment owns a `numpy.random.Generator`; resetting environment b with seed s draws its
density and start from ``default_rng(s)`` alone, so results do not depend on the batch size.

Nothing invalid is ever scored: `step` refuses actions that are not real numbers (bool, complex,
str) or not finite (naming the environment and robot) and environments never reset, and a J that
is not finite raises `FloatingPointError`. `reset` checks every argument (seeds, indices,
positions) before it changes any state.
"""

from __future__ import annotations

import math
import operator
from typing import Any, Sequence

import numba
import numpy as np

from coverage_env.config import CoverageConfig
from coverage_env.density import GaussianMixture, normalize, pixel_sums, row_tables, zero_row_tables
from coverage_env.domain import Domain
from coverage_env.geometry import (MAP_CHANNELS, CellMoments, cell_moments, edge_list, explore, explored_mask,
                                   explored_moments, grow_intervals, limit_range, local_maps, window_bounds)
from coverage_env.oracle import Oracle

_START_ATTEMPTS = 1000
_AREA_CHUNK = 65536  # configurations per kernel call of `area_offsets` (bounds its memory)


#: The channels of `CoverageSim.map_observations` whose values are x and y components.
MAP_VECTOR_CHANNELS = (1, 2)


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
        self.tables = zero_row_tables(b, nx, ny)
        self.pixel_sums = np.zeros((b, nx + 1, ny + 1)) if config.memory else None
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
        self._estimates = np.zeros((b, n, 2)) if config.position_noise > 0 else None
        self._observed: CellMoments | None = None
        self._area_tables: np.ndarray | None = None
        self.reward = np.zeros(b)
        self.previous_reward = np.zeros(b)
        self.started = np.zeros(b, dtype=bool)
        self.square = config.sensor == "square"
        self.sensor_reach = config.sensor_size / 2.0 if self.square else config.sensing_radius
        self.map_moments: tuple[np.ndarray, np.ndarray] | None = None
        self._everything: tuple[np.ndarray, np.ndarray] | None = None
        self.peak_density = np.zeros(b)  # the largest φ of each env's raster
        if config.memory:
            self.sensor_pixels = int(round(config.sensor_size / config.resolution))
            self.local_pixels = 0 if config.local_map_size is None else int(round(config.local_map_size / config.resolution))
            run_dtype = np.int16 if ny < 2**15 else np.int32
            self.explored = np.zeros((b, n, nx, 4, 2), dtype=run_dtype)
            self.explored_counts = np.zeros((b, n, nx), dtype=np.int16)
            self.union_explored = np.zeros((b, 1, nx, 4, 2), dtype=run_dtype)
            self.union_counts = np.zeros((b, 1, nx), dtype=np.int16)
            self.unknown_value = np.zeros(b)
            if config.unknown_importance > 0:
                # a map's mass can exceed 1 by the unknown value over the whole domain
                self._feature_bounds[1][2] = np.float32(1.0 + config.unknown_importance * self.domain.area / config.resolution**2)

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        seeds: Sequence[int | None] | None = None,
        positions: np.ndarray | None = None,
        env_indices: Sequence[int] | None = None,
    ) -> None:
        """Start new episodes in the environments `env_indices` (default: all).

        Args:
            seeds: one seed (a non-negative integer, or None: keep drawing from the environment's
                generator) per reset environment.
            positions: optional (len(env_indices), N, 2) start positions, validated to lie in the
                domain; default: the clustered random start of the config.

        Every argument is checked before any state changes: a refused reset (`ValueError`) leaves
        the sim as it was.
        """
        indices = self.validate_env_indices(env_indices)
        seeds = self.validate_seeds([None] * len(indices) if seeds is None else seeds, len(indices))
        if positions is not None:
            positions = self.validate_positions(positions, len(indices))
        for slot, (b, seed) in enumerate(zip(indices, seeds)):
            if seed is not None:
                self.rngs[b] = np.random.default_rng(seed)
            rng = self.rngs[b]
            if self.fixed_density is None and self.config.peak_range is not None:
                mixture = GaussianMixture.random_coveragecontrol(
                    self.domain, self.config.n_peaks, self.config.sigma_range, self.config.peak_range, rng)
                self.means[b], self.sigmas[b], self.weights[b] = mixture.means, mixture.sigmas, mixture.weights
                self.density[b] = mixture.rasterize_integrated(self.domain, self.config.truncation)
            elif self.fixed_density is None:
                mixture = GaussianMixture.random(self.domain, self.config.n_peaks, self.config.sigma_range, rng)
                self.means[b], self.sigmas[b], self.weights[b] = mixture.means, mixture.sigmas, mixture.weights
                self.density[b] = mixture.rasterize(self.domain)
            else:
                self.density[b] = self.fixed_density
            self.tables[b] = row_tables(self.density[b], self.domain)
            if self.pixel_sums is not None:
                self.pixel_sums[b] = pixel_sums(self.density[b])
            if positions is not None:
                self.positions[b] = positions[slot]
            elif self.config.start == "uniform":
                self.positions[b] = self.domain.sample(rng, self.config.n_robots)
            else:
                self.positions[b] = self._clustered_start(rng)
            self.steps[b] = 0
        self.started[indices] = True
        self.peak_density[indices] = self.density[indices].reshape(len(indices), -1).max(-1)
        if self.config.memory:
            self.explored_counts[indices] = 0
            self.union_counts[indices] = 0
            self.unknown_value[indices] = self.config.unknown_importance * self.peak_density[indices]
            self._explore(indices)
        self._update(indices)
        self.previous_reward[indices] = self.reward[indices]

    def validate_env_indices(self, env_indices: Any) -> np.ndarray:
        """(K,) int64 environment indices (all of them for None), or `ValueError` if one is not an
        integer in [0, B) or repeats."""
        if env_indices is None:
            return np.arange(self.n_envs)
        array = np.asarray(env_indices)
        if array.ndim != 1 or (array.size and array.dtype.kind not in "iu"):
            raise ValueError(f"env_indices must be a sequence of integers, got {env_indices!r}")
        array = array.astype(np.int64)
        outside = (array < 0) | (array >= self.n_envs)
        if outside.any():
            raise ValueError(f"env_indices {array[outside].tolist()} outside [0, {self.n_envs})")
        if len(np.unique(array)) != len(array):
            raise ValueError(f"env_indices {array.tolist()} name an environment twice")
        return array

    @staticmethod
    def validate_seeds(seeds: Any, count: int) -> list[int | None]:
        """`count` seeds as Python ints (or None), or `ValueError` naming the first seed that is not
        a non-negative integer (a float such as 1.5 or 2.0, a bool, a negative number)."""
        try:
            seeds = list(seeds)
        except TypeError:
            raise ValueError(f"seeds must be a sequence of {count} seed(s), got {seeds!r}") from None
        if len(seeds) != count:
            raise ValueError(f"got {len(seeds)} seeds for {count} environments")
        checked: list[int | None] = []
        for slot, seed in enumerate(seeds):
            if seed is not None:
                try:
                    if isinstance(seed, (bool, np.bool_)):
                        raise TypeError
                    seed = operator.index(seed)
                except TypeError:
                    raise ValueError(f"seed {seed!r} (position {slot}) must be an integer >= 0 or None") from None
                if seed < 0:
                    raise ValueError(f"seed {seed} (position {slot}) must be an integer >= 0 or None")
            checked.append(seed)
        return checked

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
        return self._advance(self.validate_actions(actions))

    def _advance(self, actions: np.ndarray) -> np.ndarray:
        """`step` on environments that were all reset, with `actions` that passed the checks of
        `validate_actions` (`CoverageEnv` validates its own and steps only after a reset)."""
        actions = limit_speed(actions, self.config.max_speed)
        self.positions = self.constrain_motion(self.positions, self.positions + actions)
        self.steps += 1
        self.previous_reward = self.reward.copy()
        if self.config.memory:
            self._explore(np.arange(self.n_envs))
        self._update(np.arange(self.n_envs))
        return self.rewards()

    def validate_actions(self, actions: Any) -> np.ndarray:
        """(B, N, 2) float64 `actions`, or `ValueError` naming the first bad environment and robot.
        Actions must be real numbers: integer or float arrays (not bool, complex, str or object)."""
        expected = (self.n_envs, self.config.n_robots, 2)
        try:
            array = np.asarray(actions)
        except (TypeError, ValueError):
            array = None
        if array is None or array.dtype.kind not in "iuf":
            kind = type(actions).__name__ if array is None else f"{type(actions).__name__} of {array.dtype}"
            raise ValueError(f"actions must be real numbers (int or float) of shape {expected}, got {kind}")
        array = array.astype(np.float64, copy=False)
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

    def _explore(self, indices: np.ndarray) -> None:
        """Mark the sensor windows of the robots of environments `indices` explored (their own
        sets, and the union's, which takes every robot's window in turn)."""
        windows = window_bounds(self.positions[indices], self.domain.origin, self.domain.resolution, self.sensor_pixels,
                                self.domain.shape)
        self.explored = grow_intervals(self.explored, self.explored_counts, 1)
        self.union_explored = grow_intervals(self.union_explored, self.union_counts, windows.shape[1])
        every = len(indices) == self.n_envs
        own_runs = self.explored if every else self.explored[indices]
        own_counts = self.explored_counts if every else self.explored_counts[indices]
        union_runs = self.union_explored if every else self.union_explored[indices]
        union_counts = self.union_counts if every else self.union_counts[indices]
        explore(own_runs, own_counts, windows)
        explore(union_runs, union_counts, windows, union=True)
        if not every:
            self.explored[indices], self.explored_counts[indices] = own_runs, own_counts
            self.union_explored[indices], self.union_counts[indices] = union_runs, union_counts

    def _update(self, indices: np.ndarray) -> None:
        self.moments = self._moments_at(self.positions, indices, self.moments)
        if self._estimates is not None:
            self._estimate(indices)
            self._observed = self._moments_at(self._estimates, indices, self._observed)
        if self.config.memory:
            if len(indices) == self.n_envs or self.map_moments is None:
                self.map_moments = self.local_map_moments()
            else:
                for kept, fresh in zip(self.map_moments, self.local_map_moments(indices)):
                    kept[indices] = fresh
        reward = self.moments.reward
        broken = ~np.isfinite(reward)
        if broken.any():
            raise FloatingPointError(f"coverage J is not finite in environment(s) {np.flatnonzero(broken).tolist()}")
        self.reward = reward

    def _moments_at(self, positions: np.ndarray, indices: np.ndarray, kept: CellMoments | None) -> CellMoments:
        """`kept` with the environments `indices` recomputed at `positions` (B, N, 2), the graph
        cut at ``comm_radius`` by the distances between those positions (all of `kept` computed
        if it is None)."""
        radius, square = self.sensor_reach, self.square
        origin, h = self.domain.origin, self.domain.resolution
        if len(indices) == self.n_envs:
            kept = cell_moments(positions, self.tables, origin, h, radius, square=square)
        else:
            fresh = cell_moments(positions[indices], self.tables, origin, h, radius, slots=indices, square=square)
            if kept is None:
                kept = cell_moments(positions, self.tables, origin, h, radius, square=square)
            for name in fresh.__dataclass_fields__:
                getattr(kept, name)[indices] = getattr(fresh, name)
        if math.isfinite(self.config.comm_radius):
            limit_range(kept.adjacency, positions, self.config.comm_radius, indices)
        return kept

    def _estimate(self, indices: np.ndarray) -> None:
        """Draw the position estimates of the environments `indices`, each from its own generator."""
        x0, y0, x1, y1 = self.domain.bounds
        sigma, n = self.config.position_noise, self.config.n_robots
        for b in indices:
            noisy = self.positions[b] + self.rngs[b].normal(0.0, sigma, (n, 2))
            self._estimates[b] = np.minimum(np.maximum(noisy, (x0, y0)), (x1, y1))

    @property
    def estimates(self) -> np.ndarray:
        """(B, N, 2) the positions the robots observe with: `positions` with ``position_noise``'s
        error (`positions` itself when it is 0)."""
        return self.positions if self._estimates is None else self._estimates

    @property
    def observed(self) -> CellMoments:
        """Cell moments at the `estimates`: the cells, masses and graph the robots observe
        (``moments`` itself without position noise)."""
        return self.moments if self._estimates is None else self._observed

    # ------------------------------------------------------------- read-outs
    def rewards(self) -> np.ndarray:
        """(B,) the reward of `config.reward_mode` for the last transition, times `config.reward_scale`."""
        reward = self.reward - self.previous_reward if self.config.reward_mode == "delta" else self.reward
        return reward * self.config.reward_scale

    def features(self) -> np.ndarray:
        """(B, N, 3) float32 node features [p - c(r), m(r)] at the `estimates`, clipped to
        `feature_bounds`."""
        low, high = self._feature_bounds
        feats = np.empty(self.positions.shape[:2] + (3,), dtype=np.float32)
        if self.config.memory:
            mass, centroid = self.map_moments
        else:
            mass, centroid = self.observed.mass, self.observed.centroid
        np.subtract(self.estimates, centroid, out=feats[..., :2], casting="same_kind")
        feats[..., 2] = mass
        return np.minimum(np.maximum(feats, low, out=feats), high, out=feats)

    # ------------------------------------------------------------- explored maps
    def _require_memory(self) -> None:
        if not self.config.memory:
            raise RuntimeError("explored maps need CoverageConfig.memory=True")

    def local_map_moments(self, env_indices: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Mass (B, N) and centroid (B, N, 2) of each robot's local Voronoi cell (robots within
        `comm_radius`, clipped to its `local_map_size` window) on its own explored map:
        CoverageControl's DecentralizedCVT goal. These are the features with memory. With
        `env_indices`, those environments' only (in that order). At the `estimates`."""
        self._require_memory()
        envs = slice(None) if env_indices is None else np.asarray(env_indices, dtype=np.int64)
        return explored_moments(self.estimates[envs], self.tables, self.explored[envs], self.explored_counts[envs],
                                self.unknown_value[envs], self.domain.origin, self.domain.resolution, True,
                                self.config.comm_radius, self.local_pixels, peaks=self.peak_density,
                                slots=None if env_indices is None else envs)

    def union_map_moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Mass (B, N) and centroid (B, N, 2) of each robot's whole Voronoi cell on the union of
        the team's explored maps (CoverageControl's system explored map): the CentralizedCVT goal."""
        self._require_memory()
        return explored_moments(self.positions, self.tables, self.union_explored, self.union_counts, self.unknown_value,
                                self.domain.origin, self.domain.resolution, False, peaks=self.peak_density)

    def map_observations(self) -> np.ndarray:
        """(B, N, `MAP_CHANNELS`, S, S) float32, S = `obs_map_size`: LPAC's perception input per
        robot (CoverageControl's ``CoverageEnvUtils.get_maps`` with communication maps), and what
        the robot has explored, each robot's window and neighbours placed by the `estimates`:

        0. its explored map in the `local_map_size` window around its nearest grid point, in
           CoverageControl's units (the density's largest pixel is 1, unexplored pixels
           `unknown_importance`, outside the world 0), average-pooled to S x S (CoverageControl
           resizes with antialiased bilinear interpolation; the area average is used here);
        1, 2. the robots within `comm_radius` (all of them, as CoverageControl's
           ``GetRelativePositonsNeighbors``, not only Voronoi neighbours): at cell
           round(Δ · S / (2 R h) + S / 2 - h / 2) the sum of their Δx / R and Δy / R;
        3. the boundary: the fraction of each pooled cell outside the world;
        4. the explored share: the fraction of each pooled cell the robot has sensed. Channel 0
           alone cannot tell an explored pixel of zero density from an unexplored one (with
           `unknown_importance` 0, CoverageControl's default, both are 0); this channel can.
        """
        self._require_memory()
        config = self.config
        size = config.obs_map_size
        window = self.local_pixels
        scale = 1.0 / self.peak_density
        return local_maps(self.estimates, self.pixel_sums, self.explored, self.explored_counts, self.unknown_value,
                          scale, self.domain.origin, self.domain.resolution, window, size, config.comm_radius)

    def map_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(`MAP_CHANNELS`, S, S) low and high of `map_observations` for one robot."""
        size = self.config.obs_map_size
        low = np.zeros((MAP_CHANNELS, size, size), dtype=np.float32)
        high = np.ones((MAP_CHANNELS, size, size), dtype=np.float32)
        high[0] = max(1.0, self.config.unknown_importance)
        low[1:3] = -(self.config.n_robots - 1)
        high[1:3] = self.config.n_robots - 1
        return low, high

    def true_map_moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Mass (B, N) and centroid (B, N, 2) of each robot's whole Voronoi cell on the true
        density, with CoverageControl's rule for a cell without mass (the mean of its polygon's
        vertices, where `moments.centroid_full` keeps the robot's position): the ClairvoyantCVT
        goal. Needs no memory."""
        nx, ny = self.domain.shape
        if self._everything is None:
            runs = np.zeros((self.n_envs, 1, nx, 1, 2), dtype=np.int32)
            runs[..., 0, 1] = ny
            self._everything = (runs, np.ones((self.n_envs, 1, nx), dtype=np.int16))
        return explored_moments(self.positions, self.tables, *self._everything, np.zeros(self.n_envs),
                                self.domain.origin, self.domain.resolution, False, peaks=self.peak_density)

    def explored_mask(self, env_index: int = 0, robot: int | None = None) -> np.ndarray:
        """(nx, ny) bool: the pixels robot `robot` has sensed (None: the union of the team's)."""
        self._require_memory()
        ny = self.domain.shape[1]
        if robot is None:
            return explored_mask(self.union_explored[env_index, 0], self.union_counts[env_index, 0], ny)
        return explored_mask(self.explored[env_index, robot], self.explored_counts[env_index, robot], ny)

    def explored_map(self, env_index: int = 0, robot: int | None = None) -> np.ndarray:
        """(nx, ny) float64: robot `robot`'s explored map (None: the union's), φ where explored and
        ``unknown_importance`` x max φ elsewhere."""
        mask = self.explored_mask(env_index, robot)
        return np.where(mask, self.density[env_index], self.unknown_value[env_index])

    def state_bytes(self) -> dict[str, int]:
        """Bytes of state per environment, by array (with memory on, the explored runs and the
        summed-area tables included)."""
        names = ["positions", "density", "tables", "means", "sigmas", "weights"]
        if self.config.memory:
            names += ["explored", "explored_counts", "union_explored", "union_counts", "pixel_sums"]
        sizes = {name: getattr(self, name).nbytes // self.n_envs for name in names}
        sizes["moments"] = sum(getattr(self.moments, f).nbytes for f in self.moments.__dataclass_fields__
                               if getattr(self.moments, f) is not None) // self.n_envs if self.moments else 0
        return sizes

    def area_offsets(self, positions: np.ndarray | None = None) -> np.ndarray:
        """(B, N, 2) float32 p - g(r), g the area centroid of V_i ∩ A_i(r) (see the module doc), at
        the current `estimates`; given `positions` (..., N, 2), at those (e.g. a dataset's stored
        states: the one place that derives the sensed set A_i, disk or square, from the config)."""
        if self._area_tables is None:
            self._area_tables = area_tables(self.domain)
        positions = self.estimates if positions is None else positions
        return area_offsets(positions, self.domain, self.sensor_reach, self._area_tables, self.square)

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
        return peaks_sensed(self.means, self.positions, self.sensor_reach, self.square)

    def graph(self, env_index: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Voronoi-neighbour graph of one environment as the robots observe it (`observed`, at the
        `estimates`): edge index (2, E) with both directions, and weights C·||p_i - p_j|| (E,) with
        C = `edge_scale`."""
        return edge_list(self.observed.adjacency[env_index], self.estimates[env_index], self.edge_scale)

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


def peaks_sensed(means: np.ndarray, positions: np.ndarray, sensing_radius: float, square: bool = False) -> np.ndarray:
    """(..., K) bool: whether each of the means (..., K, 2) is within `sensing_radius` of one of the
    robots (..., N, 2) (leading axes broadcast); with `square`, inside the square of half side
    `sensing_radius` around it."""
    if square:
        gaps = np.abs(means[..., :, None, :] - positions[..., None, :, :]).max(axis=-1)
        return gaps.min(axis=-1) <= sensing_radius
    gaps = np.linalg.norm(means[..., :, None, :] - positions[..., None, :, :], axis=-1)
    return gaps.min(axis=-1) <= sensing_radius


def area_tables(domain: Domain) -> np.ndarray:
    """(1, *table_shape(nx, ny)) row tables of the uniform density on `domain`, for `area_offsets`."""
    return row_tables(normalize(domain.mask.astype(np.float64), domain), domain)[None]


def area_offsets(positions: np.ndarray, domain: Domain, sensing_radius: float,
                 tables: np.ndarray | None = None, square: bool = False) -> np.ndarray:
    """(..., N, 2) float32 p - g for configurations (..., N, 2) of N robots in `domain`, where g is
    the centroid by area of robot i's Voronoi cell ∩ its sensing disk of radius `sensing_radius`
    (with `square`, the square of half side `sensing_radius`).
    `tables`: `area_tables(domain)`, if the caller keeps them (built here otherwise)."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim < 2 or positions.shape[-1] != 2:
        raise ValueError(f"area_offsets: positions must be (..., N, 2), got {positions.shape}")
    flat = positions.reshape(-1, *positions.shape[-2:])
    tables = area_tables(domain) if tables is None else tables
    offsets = np.empty(flat.shape, dtype=np.float32)
    for begin in range(0, len(flat), _AREA_CHUNK):
        chunk = flat[begin : begin + _AREA_CHUNK]
        moments = cell_moments(chunk, tables, domain.origin, domain.resolution, sensing_radius, graph=False,
                               square=square)
        offsets[begin : begin + len(chunk)] = chunk - moments.centroid
    return offsets.reshape(positions.shape)


def limit_speed(actions: np.ndarray, max_speed: float, dtype: type = np.float64) -> np.ndarray:
    """The speed law: each finite action (..., 2) scaled down to norm `max_speed` where it is
    longer (also where its norm overflows float64: such an action is first divided by its largest
    component), computed in float64 and returned as `dtype` (the policies ask for the action
    space's float32)."""
    actions = np.asarray(actions, dtype=np.float64)
    limited = np.empty(actions.shape)
    _limit_speed(np.ascontiguousarray(actions).reshape(-1, 2), float(max_speed), limited.reshape(-1, 2))
    return limited if dtype is np.float64 else limited.astype(dtype)


@numba.njit(cache=True)
def _limit_speed(actions, max_speed, out):
    for m in range(actions.shape[0]):
        x, y = actions[m, 0], actions[m, 1]
        norm = np.hypot(x, y)
        if np.isinf(norm):
            largest = max(abs(x), abs(y))
            x, y = x / largest, y / largest
            norm = np.hypot(x, y)
        scale = min(1.0, max_speed / max(norm, 1e-300))
        out[m, 0] = x * scale
        out[m, 1] = y * scale
