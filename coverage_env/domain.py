"""Domains: where the robots live, as a polygon outline and a pixel raster.

A `Domain` is a raster of square pixels of side `resolution` over a bounding box, with a boolean
`mask` of the pixels whose centres lie inside. The raster is indexed ``[ix, iy]``: rows run along
x and each row extends along y. The mask is the domain: densities are zero outside it and robots
may only stand on inside pixels, so a non-convex room behaves exactly as drawn on the raster.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Domain:
    """A planar domain rasterized on a regular grid.

    Attributes:
        origin: (x0, y0), the lower-left corner of the raster.
        resolution: side h of one pixel.
        mask: (nx, ny) bool, True for pixels inside the domain.
        outline: (V, 2) polygon drawn by renderers (the rectangle, the user's polygon, or the
            raster's bounding box for a mask domain).
    """

    origin: tuple[float, float]
    resolution: float
    mask: np.ndarray
    outline: np.ndarray

    def __post_init__(self) -> None:
        self.mask.flags.writeable = False
        self.outline.flags.writeable = False

    @classmethod
    def rectangle(cls, width: float, length: float, resolution: float) -> "Domain":
        """The rectangle [0, width] x [0, length]; `resolution` must divide both extents."""
        nx, ny = _cells(width, resolution, "width", exact=True), _cells(length, resolution, "length", exact=True)
        _check_raster_size(nx, ny)
        outline = np.array([[0.0, 0.0], [width, 0.0], [width, length], [0.0, length]])
        return cls((0.0, 0.0), float(resolution), np.ones((nx, ny), dtype=bool), outline)

    @classmethod
    def polygon(cls, vertices: Any, resolution: float) -> "Domain":
        """A simple polygon (convex or not) given by its (V, 2) vertices in order; repeated
        consecutive vertices (a closing copy of the first one, say) are dropped. The raster covers
        the polygon's bounding box, rounded up to whole pixels; a pixel is inside where its
        centre is."""
        from matplotlib.path import Path

        vertices = np.asarray(vertices, dtype=float)
        if vertices.ndim != 2 or vertices.shape[1] != 2 or len(vertices) < 3:
            raise ValueError(f"domain polygon must be a (V >= 3, 2) array, got shape {vertices.shape}")
        if not np.all(np.isfinite(vertices)):
            raise ValueError("domain polygon has non-finite vertices")
        vertices = vertices[np.any(vertices != np.roll(vertices, 1, axis=0), axis=1)]
        if len(vertices) < 3:
            raise ValueError("domain polygon has fewer than 3 distinct vertices")
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        relative = vertices - low
        farthest = relative[np.argmax(np.abs(relative - relative[0]).sum(axis=1))]
        spans = np.cross(relative - relative[0], farthest - relative[0])
        if not np.abs(spans).max() > 1e-12 * float(np.max(high - low)) ** 2:
            raise ValueError("domain polygon has zero area (collinear vertices)")
        crossing = _crossing_edges(relative)
        if crossing is not None:
            i, j = crossing
            raise ValueError(
                f"domain polygon intersects itself: edge {i} {_edge(vertices, i)} meets edge {j} {_edge(vertices, j)}"
            )
        nx = _cells(high[0] - low[0], resolution, "polygon width")
        ny = _cells(high[1] - low[1], resolution, "polygon height")
        _check_raster_size(nx, ny)
        centres = _pixel_centres((float(low[0]), float(low[1])), resolution, nx, ny)
        inside = Path(vertices).contains_points(centres.reshape(-1, 2)).reshape(nx, ny)
        if not inside.any():
            raise ValueError("domain polygon contains no pixel centre at this resolution")
        return cls((float(low[0]), float(low[1])), float(resolution), inside, vertices.copy())

    @classmethod
    def from_config(cls, config: Any) -> "Domain":
        """The domain a `CoverageConfig` describes."""
        if config.domain is None:
            return cls.rectangle(config.width, config.length, config.resolution)
        if isinstance(config.domain, Domain):
            if not math.isclose(config.domain.resolution, config.resolution):
                raise ValueError(
                    f"CoverageConfig.domain has resolution {config.domain.resolution}, "
                    f"but CoverageConfig.resolution is {config.resolution}"
                )
            return config.domain
        return cls.polygon(config.domain, config.resolution)

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny), the raster's size."""
        return self.mask.shape

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the raster."""
        nx, ny = self.shape
        x0, y0 = self.origin
        return x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution

    @property
    def area(self) -> float:
        """Area of the inside pixels."""
        return float(self.mask.sum()) * self.resolution**2

    @functools.cached_property
    def is_box(self) -> bool:
        """True when every pixel is inside: motion is then a plain clip to the bounds."""
        return bool(self.mask.all())

    def has_symmetry(self, swap: bool, flip_x: bool, flip_y: bool, raster: np.ndarray | None = None) -> bool:
        """Whether the map x, y -> (y, x) if `swap`, then x -> -x if `flip_x` and y -> -y if
        `flip_y` takes the domain onto a translate of itself: whether its mask, cut to the inside
        pixels' bounding box, is unchanged by that transpose and those reversals of the raster's
        axes (the mask is the domain the robots see). Given `raster` (nx, ny), a density on the
        domain, it must also be unchanged on the inside pixels (to a relative 1e-9)."""
        rows, columns = np.flatnonzero(self.mask.any(axis=1)), np.flatnonzero(self.mask.any(axis=0))
        box = np.s_[rows[0] : rows[-1] + 1, columns[0] : columns[-1] + 1]
        mask = self.mask[box]
        if not np.array_equal(mask, mirror_raster(mask, swap, flip_x, flip_y)):
            return False
        if raster is None:
            return True
        values = np.where(mask, np.asarray(raster, dtype=float)[box], 0.0)
        return bool(np.allclose(values, mirror_raster(values, swap, flip_x, flip_y), rtol=0.0,
                                atol=1e-9 * np.abs(values).max()))

    def pixel_centres(self) -> np.ndarray:
        """(nx, ny, 2) coordinates of the pixel centres."""
        nx, ny = self.shape
        return _pixel_centres(self.origin, self.resolution, nx, ny)

    def contains(self, points: Any) -> np.ndarray:
        """Bool array: which points (..., 2) lie on a closed inside pixel, i.e. on an inside pixel
        or on its edges and corners (the domain's boundary included, inner walls too)."""
        points = np.asarray(points, dtype=float)
        x0, y0, x1, y1 = self.bounds
        in_box = (points[..., 0] >= x0) & (points[..., 0] <= x1) & (points[..., 1] >= y0) & (points[..., 1] <= y1)
        if self.is_box:
            return in_box
        safe = np.where(in_box[..., None], points, self.origin)
        nx, ny = self.shape
        u = (safe[..., 0] - self.origin[0]) / self.resolution
        v = (safe[..., 1] - self.origin[1]) / self.resolution
        # A point on a pixel edge (u or v integral) touches the pixels on both sides of it.
        columns = [np.clip(i, 0, nx - 1).astype(np.int64) for i in (np.floor(u), np.ceil(u) - 1)]
        rows = [np.clip(j, 0, ny - 1).astype(np.int64) for j in (np.floor(v), np.ceil(v) - 1)]
        inside = np.zeros(in_box.shape, dtype=bool)
        for ix in columns:
            for iy in rows:
                inside |= self.mask[ix, iy]
        return in_box & inside

    def pixel_index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices (ix, iy) of the pixels holding the points, clipped to the raster."""
        nx, ny = self.shape
        ix = np.clip(np.floor((points[..., 0] - self.origin[0]) / self.resolution).astype(np.int64), 0, nx - 1)
        iy = np.clip(np.floor((points[..., 1] - self.origin[1]) / self.resolution).astype(np.int64), 0, ny - 1)
        return ix, iy

    def sample(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """`count` points uniform over the inside pixels."""
        inside = self._inside_pixels
        picks = inside[rng.integers(0, len(inside), size=count)]
        ix, iy = np.unravel_index(picks, self.shape)
        offsets = rng.random((count, 2))
        x = self.origin[0] + (ix + offsets[:, 0]) * self.resolution
        y = self.origin[1] + (iy + offsets[:, 1]) * self.resolution
        return np.stack([x, y], axis=-1)

    @functools.cached_property
    def _inside_pixels(self) -> np.ndarray:
        return np.flatnonzero(self.mask.ravel())

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly form; `from_json` inverts it."""
        return {
            "origin": list(self.origin),
            "resolution": self.resolution,
            "mask": self.mask.astype(int).tolist(),
            "outline": self.outline.tolist(),
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "Domain":
        """Inverse of `to_json`."""
        return cls(
            (float(data["origin"][0]), float(data["origin"][1])),
            float(data["resolution"]),
            np.asarray(data["mask"], dtype=bool),
            np.asarray(data["outline"], dtype=float),
        )


def mirror_raster(raster: np.ndarray, swap: bool, flip_x: bool, flip_y: bool) -> np.ndarray:
    """`raster` (nx, ny), indexed [x, y], mapped by x, y -> (y, x) if `swap`, then x -> -x if
    `flip_x` and y -> -y if `flip_y` (about the raster's centre)."""
    if swap:
        raster = raster.T
    if flip_x:
        raster = raster[::-1, :]
    if flip_y:
        raster = raster[:, ::-1]
    return raster


def l_shaped_room(size: float = 20.0, notch: float = 10.0) -> np.ndarray:
    """Vertices of a non-convex L-shaped room: a size x size square minus its top-right notch."""
    return np.array(
        [[0.0, 0.0], [size, 0.0], [size, size - notch], [size - notch, size - notch], [size - notch, size], [0.0, size]]
    )


#: Largest raster accepted (4096 x 4096 pixels): the simulator keeps 40 bytes per pixel per environment.
MAX_PIXELS = 4096 * 4096


def _cells(extent: float, resolution: float, name: str, exact: bool = False) -> int:
    """Pixels along an extent: its ratio to `resolution` rounded up, or, with `exact`, required
    to be a whole number (to 1e-9), so that the raster is the extent."""
    if not extent > 0:
        raise ValueError(f"domain {name} must be > 0, got {extent}")
    ratio = extent / resolution
    if math.isclose(ratio, round(ratio), rel_tol=1e-9) and round(ratio) >= 1:
        return int(round(ratio))
    if exact:
        raise ValueError(
            f"resolution {resolution} does not divide the domain {name} {extent} ({ratio:.6g} pixels): "
            "choose a resolution that fits a whole number of pixels (at least one)"
        )
    return max(int(math.ceil(ratio)), 1)


def _check_raster_size(nx: int, ny: int) -> None:
    if nx * ny > MAX_PIXELS:
        raise ValueError(
            f"domain raster of {nx} x {ny} = {nx * ny:.3g} pixels (about {40 * nx * ny / 2**30:.3g} GiB per "
            f"environment) exceeds MAX_PIXELS = {MAX_PIXELS}: use a coarser resolution or a smaller domain"
        )


def _edge(vertices: np.ndarray, i: int) -> str:
    return f"{vertices[i].tolist()} -> {vertices[(i + 1) % len(vertices)].tolist()}"


def _crossing_edges(vertices: np.ndarray) -> tuple[int, int] | None:
    """The first pair of edges (i, j) of the closed polygon that meet other than at the vertex two
    neighbouring edges share (crossing, touching, or folding back onto each other), or None."""
    count = len(vertices)
    starts, ends = vertices, np.roll(vertices, -1, axis=0)
    directions = ends - starts
    following = np.roll(directions, -1, axis=0)
    folds = (np.cross(directions, following) == 0) & (np.einsum("ij,ij->i", directions, following) < 0)
    if folds.any():
        i = int(np.argmax(folds))
        return i, (i + 1) % count
    i, j = np.triu_indices(count, 2)
    keep = ~((i == 0) & (j == count - 1))
    i, j = i[keep], j[keep]
    p, p2, q, q2 = starts[i], ends[i], starts[j], ends[j]
    s1, s2, s3, s4 = _side(q, q2, p), _side(q, q2, p2), _side(p, p2, q), _side(p, p2, q2)
    meets = (s1 * s2 < 0) & (s3 * s4 < 0)
    meets |= (s1 == 0) & _within(p, q, q2)
    meets |= (s2 == 0) & _within(p2, q, q2)
    meets |= (s3 == 0) & _within(q, p, p2)
    meets |= (s4 == 0) & _within(q2, p, p2)
    if not meets.any():
        return None
    first = int(np.argmax(meets))
    return int(i[first]), int(j[first])


def _side(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of the turn a -> b -> c: +1 left, -1 right, 0 collinear."""
    return np.sign(np.cross(b - a, c - a))


def _within(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether each point lies in the bounding box of segment a-b (on it, if collinear with it)."""
    return np.all((np.minimum(a, b) <= point) & (point <= np.maximum(a, b)), axis=-1)


def _pixel_centres(origin: tuple[float, float], resolution: float, nx: int, ny: int) -> np.ndarray:
    x = origin[0] + (np.arange(nx) + 0.5) * resolution
    y = origin[1] + (np.arange(ny) + 0.5) * resolution
    return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)
