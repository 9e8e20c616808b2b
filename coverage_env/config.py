"""`CoverageConfig`: every parameter of a coverage environment, validated once.

The defaults are the "paper config" of Gosrich et al. (ICRA 2022): an 8 x 40 rectangle, a density
of five Gaussian peaks, ten robots with sensing radius 2 and a 64-step horizon.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from collections.abc import Callable, Mapping
from typing import Any, NoReturn

import numpy as np

from coverage_env.files import jsonable

#: Radius of the disk the robots start in. Chosen so that Lloyd's limited-range law covers
#: 40-50 % of the peaks at t = 64 (paper: 45 %); see docs/calibration.md.
CALIBRATED_INIT_SPREAD = 4.5

REWARD_MODES = ("coverage", "delta")
OBS_MODES = ("paper", "dict", "maps")
SENSORS = ("disk", "square")
#: Fields added after the paper config; `CoverageConfig.to_json` omits them at their defaults.
LATER_FIELDS = ("comm_radius", "sensor", "sensor_size", "memory", "unknown_importance", "local_map_size",
                "peak_range", "truncation", "obs_map_size", "start", "reward_scale", "position_noise")
STARTS = ("cluster", "uniform")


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
    """``"coverage"``: reward J(p_t) each step; ``"delta"``: J(p_t) - J(p_{t-1}) (both times `reward_scale`)."""

    reward_scale: float = 1.0
    """Factor on every reward (not on J itself where it is reported, e.g. the caption of a frame).
    ``coverage_env/CoverageRL-v0`` scales delta J with it (`coverage_env.RL_FIELDS`)."""

    obs_mode: str = "paper"
    """``"paper"``: Box(3) [p - c, m]; ``"dict"``: those features plus neighbour displacements;
    ``"maps"`` (needs `memory`, `local_map_size` and a finite `comm_radius`): those features plus
    LPAC's perception input, `coverage_env.sim.MAP_CHANNELS` channels of `obs_map_size`² (explored
    local map, the neighbours within `comm_radius` as relative x and y, the boundary, the explored
    share); see `coverage_env.env.CoverageEnv`."""

    max_neighbours: int = 6
    """Number of neighbour slots in ``obs_mode="dict"`` observations (nearest neighbours first)."""

    edge_scale: float | None = None
    """Constant C of the edge weights w_ij = C ||p_i - p_j||; `None` means sqrt(N / area)."""

    comm_radius: float = math.inf
    """Communication range R: the graph keeps only the Voronoi neighbours i, j with
    ||p_i - p_j|| < R, everywhere the graph is used (`graph()`, infos, dict observations, GNN
    inputs, `sim.moments.adjacency`). `math.inf` (default, the paper's) keeps every Voronoi
    neighbour. The strict inequality is CoverageControl's (``relative_pos.norm() <
    pCommunicationRange`` in ``algorithms/decentralized_cvt.h``)."""

    sensor: str = "disk"
    """Sensing footprint A_i: ``"disk"`` (default, the paper's) of radius `sensing_radius`, or
    ``"square"``, CoverageControl's axis-aligned window of side `sensor_size` centred on the
    robot (``pSensorSize``, "Assuming square sensor FOV", ``parameters.h``). With ``"square"``,
    m_i and c_i are those of V_i ∩ square and "peaks covered" counts peaks inside some robot's
    window; `sensing_radius` is then unused."""

    sensor_size: float | None = None
    """Side of the square sensor window (``sensor="square"`` only, where it is required; `None`
    otherwise). With `memory` it must be an even number of pixels, as CoverageControl requires
    ("NOTE: Needs to be even", ``pSensorSize``)."""

    memory: bool = False
    """Whether every robot keeps an explored map (CoverageControl's robot map): the density it has
    sensed so far, `unknown_importance` elsewhere. Sensing marks the pixels of CoverageControl's
    window (``MapUtils::ComputeOffsets``: the `sensor_size` / `resolution` pixels around the grid
    point nearest the robot, clipped to the map) at reset and after every step. With memory the
    features [p - c, m] are computed on the robot's own explored map over its local Voronoi cell
    (the robots within `comm_radius`, clipped to the `local_map_size` window): CoverageControl's
    DecentralizedCVT. Needs the rectangular domain and ``sensor="square"``."""

    unknown_importance: float = 0.0
    """Value of an unexplored pixel in a robot's explored map, as a fraction of the density's
    largest pixel value (CoverageControl's ``pUnknownImportance``: "fraction of the largest
    importance of a grid cell"). CoverageControl applies it only with
    ``pRobotMapUseUnknownImportance = true``; its default (false) leaves unexplored pixels at 0,
    which is this default. Used with `memory` only."""

    local_map_size: float | None = None
    """Side of the window, centred on the robot's nearest grid point, that bounds the local
    Voronoi cell of the memory features (CoverageControl's ``pLocalMapSize``, in world units
    here: pixels x `resolution`); an even number of pixels. `None`: the whole domain."""

    peak_range: tuple[float, float] | None = None
    """`None` (default, the paper's): equal peak weights, density evaluated at pixel centres.
    A pair (low, high): CoverageControl's features (``CoverageSystem`` constructor,
    ``coverage_system.cpp``): each Gaussian's scale uniform in [low, high] (``pMinPeak``,
    ``pMaxPeak``), each pixel the scaled Gaussian's probability integrated over the pixel (the
    erfc form of ``WorldIDF::ComputeImportanceBND``), summed over the features whose
    standardized distance to the pixel's midpoint is <= `truncation`."""

    truncation: float = math.inf
    """k of CoverageControl's truncation at k·σ (``pTruncationBND``); `peak_range` must be set for
    a finite value."""

    obs_map_size: int = 32
    """Side, in cells, of the pooled map channels of ``obs_mode="maps"`` (LPAC's ``CNNMapSize = 32``,
    ``params/eval.toml``); `local_map_size` must be a whole multiple of it in pixels."""

    start: str = "cluster"
    """``"cluster"`` (default, the paper's): the `init_spread` disk start. ``"uniform"``: every
    robot uniform in the domain, CoverageControl's start (``env_point_dist`` over
    [0, ``pRobotInitDist``]² with ``pRobotInitDist`` = the world's side)."""

    position_noise: float = 0.0
    """Standard deviation σ, in world units, of the error in the position estimates the robots
    observe with: each step (and at reset) every robot's estimate is its true position plus an
    independent N(0, σ² I) draw from the environment's generator, clipped to the domain's bounding
    box (CoverageControl's ``pPositionsNoiseSigma``, "ensure within bounds"). Every observation is
    built from the estimates (a robot's features and its Voronoi cell, the neighbour graph and
    relative positions, infos, map observations and their communication channels, area offsets);
    the true positions move, sense (the explored maps mark the window where the robot is) and are
    scored. 0 (default): the estimates are the true positions and no number is drawn."""

    def __post_init__(self) -> None:
        positive = (lambda v: is_real(v) and math.isfinite(v) and v > 0, "must be a finite number > 0")
        check_fields(self, {
            "width": positive, "length": positive, "resolution": positive, "max_speed": positive,
            "reward_scale": positive,
            "position_noise": (lambda v: is_real(v) and math.isfinite(v) and v >= 0,
                               "must be a finite number >= 0 (world units)"),
            "sensing_radius": (lambda v: is_real(v) and not math.isnan(v) and v >= 0, "must be >= 0 (math.inf allowed)"),
            "init_spread": (lambda v: is_real(v) and math.isfinite(v) and v >= 0, "must be a finite number >= 0"),
            **{name: (lambda v, low=low: is_int(v) and v >= low, f"must be an integer >= {low}")
               for name, low in (("n_robots", 1), ("max_cycles", 1), ("n_peaks", 1), ("max_neighbours", 0))},
        })
        low, high = _pair(self.sigma_range, "sigma_range")
        if not (0 < low <= high and math.isfinite(high)):
            reject(self, "sigma_range", "must be (low, high) with 0 < low <= high < inf")
        if self.reward_mode not in REWARD_MODES:
            reject(self, "reward_mode", f"must be one of {REWARD_MODES}")
        if self.obs_mode not in OBS_MODES:
            reject(self, "obs_mode", f"must be one of {OBS_MODES}")
        if self.edge_scale is not None and (
            not is_real(self.edge_scale) or not math.isfinite(self.edge_scale) or not self.edge_scale > 0
        ):
            reject(self, "edge_scale", "must be None or a finite number > 0")
        if self.obs_mode == "dict" and self.max_neighbours < 1:
            reject(self, "max_neighbours", 'must be >= 1 with obs_mode="dict"')
        object.__setattr__(self, "sigma_range", (float(low), float(high)))
        self._check_coveragecontrol_fields()
        self._check_domain_and_density()

    def _check_coveragecontrol_fields(self) -> None:
        """Validate the fields added for CoverageControl's task (comm range, square sensor,
        memory, its density and start)."""
        if not is_real(self.comm_radius) or math.isnan(self.comm_radius) or not self.comm_radius > 0:
            reject(self, "comm_radius", "must be a number > 0 (math.inf allowed)")
        if self.sensor not in SENSORS:
            reject(self, "sensor", f"must be one of {SENSORS}")
        if self.sensor == "square":
            if (self.sensor_size is None or not is_real(self.sensor_size) or not math.isfinite(self.sensor_size)
                    or not self.sensor_size > 0):
                reject(self, "sensor_size", 'must be a finite number > 0 with sensor="square"')
        elif self.sensor_size is not None:
            reject(self, "sensor_size", 'must be None with sensor="disk" (use sensing_radius)')
        if not isinstance(self.memory, (bool, np.bool_)):
            reject(self, "memory", "must be True or False")
        if not is_real(self.unknown_importance) or not math.isfinite(self.unknown_importance) or self.unknown_importance < 0:
            reject(self, "unknown_importance", "must be a finite number >= 0")
        if self.local_map_size is not None and (
            not is_real(self.local_map_size) or not math.isfinite(self.local_map_size) or not self.local_map_size > 0
        ):
            reject(self, "local_map_size", "must be None or a finite number > 0")
        if self.memory:
            if self.domain is not None:
                reject(self, "memory", "explored maps need the rectangular domain (domain=None)")
            if self.sensor != "square":
                reject(self, "memory", 'explored maps need sensor="square" (CoverageControl\'s window)')
            for name in ("sensor_size", "local_map_size"):
                value = getattr(self, name)
                if value is not None and not _even_pixels(value, self.resolution):
                    reject(self, name, f"must be an even number of pixels (resolution {self.resolution}) with memory")
        if self.peak_range is not None:
            low, high = _pair(self.peak_range, "peak_range")
            if not (0 < low <= high and math.isfinite(high)):
                reject(self, "peak_range", "must be None or (low, high) with 0 < low <= high < inf")
            object.__setattr__(self, "peak_range", (low, high))
        if not is_real(self.truncation) or math.isnan(self.truncation) or not self.truncation > 0:
            reject(self, "truncation", "must be a number > 0 (math.inf: no truncation)")
        if math.isfinite(self.truncation) and self.peak_range is None:
            reject(self, "truncation", "needs peak_range (CoverageControl's features); the paper's are untruncated")
        if self.start not in STARTS:
            reject(self, "start", f"must be one of {STARTS}")
        if not is_int(self.obs_map_size) or self.obs_map_size < 1:
            reject(self, "obs_map_size", "must be an integer >= 1")
        if self.obs_mode == "maps":
            if not self.memory or self.local_map_size is None:
                reject(self, "obs_mode", '"maps" needs memory=True and a local_map_size')
            if not math.isfinite(self.comm_radius):
                reject(self, "comm_radius", 'must be finite with obs_mode="maps" (its neighbour channels '
                       "place and scale the robots within comm_radius)")
            pixels = round(self.local_map_size / self.resolution)
            if pixels % self.obs_map_size:
                reject(self, "obs_map_size", f"must divide local_map_size in pixels ({pixels})")

    def _check_domain_and_density(self) -> None:
        """Rasterize the domain (and normalize the density) once, so that an empty, malformed,
        self-intersecting or oversized domain, a resolution that does not divide the rectangle,
        or a bad raster fails here, naming the field, rather than later inside the simulator."""
        from coverage_env.density import normalize
        from coverage_env.domain import Domain

        try:
            domain = Domain.from_config(self)
        except (TypeError, ValueError) as error:
            if self.domain is None:
                reject(self, "resolution", f"{error} (width={self.width}, length={self.length})")
            reject(self, "domain", str(error))
        if self.density is not None:
            try:
                normalize(self.density, domain)
            except (TypeError, ValueError) as error:
                reject(self, "density", str(error))

    @classmethod
    def coveragecontrol(cls, **changes: Any) -> "CoverageConfig":
        """The config of ``coverage_env/CoverageControl-v0``: CoverageControl 1.3.1's
        ``Parameters()`` defaults (see `coverage_env.coveragecontrol` for every value and its
        source); `changes` override fields."""
        from coverage_env.coveragecontrol import coveragecontrol_fields

        return cls.from_kwargs(**{**coveragecontrol_fields(), **changes})

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "CoverageConfig":
        """Build a config from keyword arguments; an unknown keyword is a `TypeError` worded as
        Python's own ("got an unexpected keyword argument 'x'"), listing the known fields."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            more = f" (and {unknown[1:]})" if len(unknown) > 1 else ""
            raise TypeError(f"CoverageConfig got an unexpected keyword argument {unknown[0]!r}{more}; "
                            f"known fields: {sorted(known)}")
        return cls(**kwargs)

    def replace(self, **changes: Any) -> "CoverageConfig":
        """A copy with some fields changed (validated like the constructor)."""
        return type(self).from_kwargs(**{**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (arrays stay arrays)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def to_json(self) -> dict[str, Any]:
        """The fields as JSON-friendly values (arrays as nested lists, inf as the string "inf").

        The fields added for CoverageControl's task (`LATER_FIELDS`) are left out where they hold
        their defaults, so that the paper config's JSON (in dataset manifests, checkpoint
        metadata, cached results) is exactly what it was before they existed; `from_json` fills
        them back in."""
        data = self.to_dict()
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for name in LATER_FIELDS:
            value = data[name]
            if value is None or isinstance(value, (bool, str, int, float, tuple)):
                if value == defaults[name] or (isinstance(value, float) and math.isinf(value) and math.isinf(defaults[name])):
                    del data[name]
        return jsonable(data)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "CoverageConfig":
        """Inverse of `to_json`; stored data with an unknown field is a `ValueError`."""
        data = dict(data)
        for name in ("sensing_radius", "comm_radius", "truncation"):
            if data.get(name) == "inf":
                data[name] = math.inf
        if isinstance(data.get("domain"), dict):
            from coverage_env.domain import Domain

            data["domain"] = Domain.from_json(data["domain"])
        elif data.get("domain") is not None:
            data["domain"] = np.asarray(data["domain"], dtype=float)
        if data.get("density") is not None:
            data["density"] = np.asarray(data["density"], dtype=float)
        for name in ("sigma_range", "peak_range"):
            if data.get(name) is not None:
                data[name] = tuple(data[name])
        try:
            return cls.from_kwargs(**data)
        except TypeError as error:  # an unknown field: bad data, not a bad call
            raise ValueError(str(error)) from None


def reject(config: Any, name: str, why: str) -> NoReturn:
    """The one error of every config dataclass's validation: ``ValueError("Class.name=value: why")``."""
    raise ValueError(f"{type(config).__name__}.{name}={getattr(config, name)!r}: {why}")


def check_fields(config: Any, rules: Mapping[str, tuple[Callable[[Any], bool], str]]) -> None:
    """Validate the fields of a config dataclass: `rules` maps a field to (a test of its value, what
    the value must be); the first field that fails is rejected (`reject`)."""
    for name, (valid, why) in rules.items():
        if not valid(getattr(config, name)):
            reject(config, name, why)


def is_real(value: Any) -> bool:
    """A real number: Python or numpy, int or float, but not bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def is_int(value: Any) -> bool:
    """An integer, Python or numpy, but not bool."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _even_pixels(value: float, resolution: float) -> bool:
    """Whether `value` is an even whole number of pixels of side `resolution`."""
    pixels = value / resolution
    return abs(pixels - round(pixels)) <= 1e-9 * max(1.0, pixels) and round(pixels) % 2 == 0 and round(pixels) > 0


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        low, high = value
        return float(low), float(high)
    except (TypeError, ValueError):
        raise ValueError(f"CoverageConfig.{name}={value!r}: must be a pair (low, high)") from None
