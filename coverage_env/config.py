"""`CoverageConfig`: every parameter of a coverage environment, validated once.

The defaults are the "paper config" of Gosrich et al. (ICRA 2022): an 8 x 40 rectangle, a density
of five Gaussian peaks, ten robots with sensing radius 2 and a 64-step horizon.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from coverage_env.files import jsonable

#: Radius of the disk the robots start in. Chosen so that Lloyd's limited-range law covers
#: 40-50 % of the peaks at t = 64 (paper: 45 %); see README "Calibration of init_spread".
CALIBRATED_INIT_SPREAD = 4.5

REWARD_MODES = ("coverage", "delta")
OBS_MODES = ("paper", "dict")


@dataclass(frozen=True)
class CoverageConfig:
    """All parameters of one coverage environment; invalid values raise `ValueError`."""

    width: float = 8.0
    """Extent of the default rectangular domain along x."""

    length: float = 40.0
    """Extent of the default rectangular domain along y."""

    domain: Any = None
    """`None` for the `width` x `length` rectangle; otherwise a polygon, given as an (V, 2) array of
    vertices (non-convex allowed), or a `coverage_env.domain.Domain`."""

    resolution: float = 0.1
    """Side of one square pixel of the density raster."""

    n_robots: int = 10
    """Number of robots N; agents are named ``robot_0`` ... ``robot_{N-1}``."""

    sensing_radius: float = 2.0
    """Sensing radius r of every robot; `math.inf` gives full information."""

    max_speed: float = 1.0
    """Largest distance a robot moves in one step; longer actions are scaled down to this norm."""

    max_cycles: int = 64
    """Episode length T: every agent is truncated after this many steps."""

    n_peaks: int = 5
    """Number of Gaussian peaks of the random importance density."""

    sigma_range: tuple[float, float] = (0.7, 1.0)
    """Standard deviations of the peaks are drawn uniformly from this interval."""

    density: Any = None
    """`None` for a random Gaussian mixture per episode; otherwise a fixed (nx, ny) raster of
    non-negative values on the domain's grid (it is masked by the domain and normalized)."""

    init_spread: float = CALIBRATED_INIT_SPREAD
    """Robots start uniformly in a disk of this radius whose centre is uniform in the domain."""

    reward_mode: str = "coverage"
    """``"coverage"``: reward J(p_t) each step; ``"delta"``: J(p_t) - J(p_{t-1})."""

    obs_mode: str = "paper"
    """``"paper"``: Box(3) [p - c, m]; ``"dict"``: those features plus neighbour displacements."""

    max_neighbours: int = 6
    """Number of neighbour slots in ``obs_mode="dict"`` observations (nearest neighbours first)."""

    edge_scale: float | None = None
    """Constant C of the edge weights w_ij = C ||p_i - p_j||; `None` means sqrt(N / area)."""

    def __post_init__(self) -> None:
        def fail(name: str, value: Any, why: str) -> None:
            raise ValueError(f"CoverageConfig.{name}={value!r}: {why}")

        for name in ("width", "length", "resolution", "max_speed"):
            value = getattr(self, name)
            if not is_real(value) or not math.isfinite(value) or value <= 0:
                fail(name, value, "must be a finite number > 0")
        if not is_real(self.sensing_radius) or math.isnan(self.sensing_radius) or self.sensing_radius < 0:
            fail("sensing_radius", self.sensing_radius, "must be >= 0 (math.inf allowed)")
        if not is_real(self.init_spread) or not math.isfinite(self.init_spread) or self.init_spread < 0:
            fail("init_spread", self.init_spread, "must be a finite number >= 0")
        for name, low in (("n_robots", 1), ("max_cycles", 1), ("n_peaks", 1), ("max_neighbours", 0)):
            value = getattr(self, name)
            if not is_int(value) or value < low:
                fail(name, value, f"must be an integer >= {low}")
        low, high = _pair(self.sigma_range, "sigma_range")
        if not (0 < low <= high and math.isfinite(high)):
            fail("sigma_range", self.sigma_range, "must be (low, high) with 0 < low <= high < inf")
        if self.reward_mode not in REWARD_MODES:
            fail("reward_mode", self.reward_mode, f"must be one of {REWARD_MODES}")
        if self.obs_mode not in OBS_MODES:
            fail("obs_mode", self.obs_mode, f"must be one of {OBS_MODES}")
        if self.edge_scale is not None and (
            not is_real(self.edge_scale) or not math.isfinite(self.edge_scale) or not self.edge_scale > 0
        ):
            fail("edge_scale", self.edge_scale, "must be None or a finite number > 0")
        if self.obs_mode == "dict" and self.max_neighbours < 1:
            fail("max_neighbours", self.max_neighbours, 'must be >= 1 with obs_mode="dict"')
        object.__setattr__(self, "sigma_range", (float(low), float(high)))
        self._check_domain_and_density(fail)

    def _check_domain_and_density(self, fail: Any) -> None:
        """Rasterize the domain (and normalize the density) once, so that an empty, malformed,
        self-intersecting or oversized domain, a resolution that does not divide the rectangle,
        or a bad raster fails here, naming the field, rather than later inside the simulator."""
        from coverage_env.density import normalize
        from coverage_env.domain import Domain

        try:
            domain = Domain.from_config(self)
        except (TypeError, ValueError) as error:
            if self.domain is None:
                fail("resolution", self.resolution, f"{error} (width={self.width}, length={self.length})")
            fail("domain", self.domain, str(error))
        if self.density is not None:
            try:
                normalize(self.density, domain)
            except (TypeError, ValueError) as error:
                fail("density", self.density, str(error))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "CoverageConfig":
        """Build a config from keyword arguments; an unknown keyword is a `ValueError`."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(f"unknown CoverageConfig field(s) {unknown}; known fields: {sorted(known)}")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> "CoverageConfig":
        """A copy with some fields changed (validated like the constructor)."""
        return type(self).from_kwargs(**{**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (arrays stay arrays)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def to_json(self) -> dict[str, Any]:
        """The fields as JSON-friendly values (arrays as nested lists, inf as the string "inf")."""
        return jsonable(self.to_dict())

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "CoverageConfig":
        """Inverse of `to_json`."""
        data = dict(data)
        if data.get("sensing_radius") == "inf":
            data["sensing_radius"] = math.inf
        if isinstance(data.get("domain"), dict):
            from coverage_env.domain import Domain

            data["domain"] = Domain.from_json(data["domain"])
        elif data.get("domain") is not None:
            data["domain"] = np.asarray(data["domain"], dtype=float)
        if data.get("density") is not None:
            data["density"] = np.asarray(data["density"], dtype=float)
        if "sigma_range" in data:
            data["sigma_range"] = tuple(data["sigma_range"])
        return cls.from_kwargs(**data)


def is_real(value: Any) -> bool:
    """A real number: Python or numpy, int or float, but not bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def is_int(value: Any) -> bool:
    """An integer, Python or numpy, but not bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        low, high = value
        return float(low), float(high)
    except (TypeError, ValueError):
        raise ValueError(f"CoverageConfig.{name}={value!r}: must be a pair (low, high)") from None
