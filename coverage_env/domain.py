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
        """The rectangle [0, width] x [0, length]."""
        nx, ny = _cells(width, resolution, "width"), _cells(length, resolution, "length")
        outline = np.array([[0.0, 0.0], [width, 0.0], [width, length], [0.0, length]])
        return cls((0.0, 0.0), float(resolution), np.ones((nx, ny), dtype=bool), outline)

    @classmethod
    def polygon(cls, vertices: Any, resolution: float) -> "Domain":
        """A simple polygon (convex or not) given by its (V, 2) vertices in order."""
        from matplotlib.path import Path

        vertices = np.asarray(vertices, dtype=float)
        if vertices.ndim != 2 or vertices.shape[1] != 2 or len(vertices) < 3:
            raise ValueError(f"domain polygon must be a (V >= 3, 2) array, got shape {vertices.shape}")
        if not np.all(np.isfinite(vertices)):
            raise ValueError("domain polygon has non-finite vertices")
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        x, y = vertices[:, 0] - low[0], vertices[:, 1] - low[1]
        area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        if not area > 1e-12 * float(np.max(high - low)) ** 2:
            # Collinear vertices: matplotlib would still "contain" the pixel centres on the line.
            raise ValueError("domain polygon has zero area (collinear vertices)")
        nx = _cells(high[0] - low[0], resolution, "polygon width")
        ny = _cells(high[1] - low[1], resolution, "polygon height")
        centres = _pixel_centres((float(low[0]), float(low[1])), resolution, nx, ny)
        inside = Path(vertices).contains_points(centres.reshape(-1, 2)).reshape(nx, ny)
        if not inside.any():
            raise ValueError("domain polygon contains no pixel centre at this resolution")
        return cls((float(low[0]), float(low[1])), float(resolution), inside, vertices.copy())

    @classmethod
    def from_mask(cls, mask: Any, resolution: float, origin: tuple[float, float] = (0.0, 0.0)) -> "Domain":
        """A domain given directly as an (nx, ny) boolean raster."""
        mask = np.asarray(mask, dtype=bool)
        if mask.ndim != 2 or not mask.any():
            raise ValueError(f"domain mask must be a 2-D array with some True pixel, got shape {mask.shape}")
        nx, ny = mask.shape
        x0, y0 = float(origin[0]), float(origin[1])
        x1, y1 = x0 + nx * resolution, y0 + ny * resolution
        outline = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        return cls((x0, y0), float(resolution), mask.copy(), outline)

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


def l_shaped_room(size: float = 20.0, notch: float = 10.0) -> np.ndarray:
    """Vertices of a non-convex L-shaped room: a size x size square minus its top-right notch."""
    return np.array(
        [[0.0, 0.0], [size, 0.0], [size, size - notch], [size - notch, size - notch], [size - notch, size], [0.0, size]]
    )


def _cells(extent: float, resolution: float, name: str) -> int:
    if not extent > 0:
        raise ValueError(f"domain {name} must be > 0, got {extent}")
    ratio = extent / resolution
    count = int(round(ratio)) if math.isclose(ratio, round(ratio), rel_tol=1e-9) else int(math.ceil(ratio))
    return max(count, 1)


def _pixel_centres(origin: tuple[float, float], resolution: float, nx: int, ny: int) -> np.ndarray:
    x = origin[0] + (np.arange(nx) + 0.5) * resolution
    y = origin[1] + (np.arange(ny) + 0.5) * resolution
    return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)
