"""Importance densities on a domain's raster, and the row prefix tables the kernel reads.

φ is piecewise constant on pixels, zero outside the domain mask, and normalized so that
Σ φ h² = 1. For every raster row (fixed x) the tables hold the cumulative integrals along y of
φ, yφ and y²φ up to each pixel edge; the integral over any interval [a, b] of a row then costs two
look-ups, exact for the piecewise-constant φ.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from coverage_env.domain import Domain

_SAFE_TOTAL = 1e-290  # below this a raster's total loses precision (subnormal values)


@dataclass(frozen=True)
class GaussianMixture:
    """Isotropic Gaussian mixture: `means` (K, 2), `sigmas` (K,), `weights` (K,) summing to 1."""

    means: np.ndarray
    sigmas: np.ndarray
    weights: np.ndarray

    @classmethod
    def random(
        cls, domain: Domain, n_peaks: int, sigma_range: tuple[float, float], rng: np.random.Generator
    ) -> "GaussianMixture":
        """Means uniform over the domain, σ uniform in `sigma_range`, equal weights."""
        means = domain.sample(rng, n_peaks)
        sigmas = rng.uniform(sigma_range[0], sigma_range[1], size=n_peaks)
        return cls(means, sigmas, np.full(n_peaks, 1.0 / n_peaks))

    @classmethod
    def random_coveragecontrol(
        cls, domain: Domain, n_peaks: int, sigma_range: tuple[float, float], peak_range: tuple[float, float],
        rng: np.random.Generator,
    ) -> "GaussianMixture":
        """CoverageControl's random features (``CoverageSystem`` constructor, v1.3.1): means
        uniform over the domain, σ uniform in `sigma_range`, each feature's scale (its "peak")
        uniform in `peak_range`. `weights` holds the scales divided by their sum (the raster is
        normalized anyway, so only their ratios matter)."""
        features = cls.random(domain, n_peaks, sigma_range, rng)
        peaks = rng.uniform(peak_range[0], peak_range[1], size=n_peaks)
        return cls(features.means, features.sigmas, peaks / peaks.sum())

    def rasterize_integrated(self, domain: Domain, truncation: float) -> np.ndarray:
        """The normalized raster (nx, ny) of CoverageControl's ``WorldIDF::GenerateMapCPU``: each
        pixel holds Σ_k w_k ∫_pixel N(μ_k, σ_k² I), the sum over the features whose standardized
        distance from the pixel's midpoint is <= `truncation` (``pTruncationBND``); the Gaussian
        integral over the pixel is the product of two differences of normal CDFs (CoverageControl's
        four ``IntegrateQuarterPlane`` erfc terms, in float64 here)."""
        from scipy.special import ndtr

        nx, ny = domain.shape
        h = domain.resolution
        x_edges = domain.origin[0] + np.arange(nx + 1) * h
        y_edges = domain.origin[1] + np.arange(ny + 1) * h
        raw = np.zeros((nx, ny))
        for mean, sigma, weight in zip(self.means, self.sigmas, self.weights):
            reach = truncation * sigma + h if np.isfinite(truncation) else np.inf
            ix0 = max(0, int(np.floor((mean[0] - reach - x_edges[0]) / h))) if np.isfinite(reach) else 0
            ix1 = min(nx, int(np.ceil((mean[0] + reach - x_edges[0]) / h))) if np.isfinite(reach) else nx
            iy0 = max(0, int(np.floor((mean[1] - reach - y_edges[0]) / h))) if np.isfinite(reach) else 0
            iy1 = min(ny, int(np.ceil((mean[1] + reach - y_edges[0]) / h))) if np.isfinite(reach) else ny
            if ix0 >= ix1 or iy0 >= iy1:
                continue
            gx = np.diff(ndtr((x_edges[ix0 : ix1 + 1] - mean[0]) / sigma))
            gy = np.diff(ndtr((y_edges[iy0 : iy1 + 1] - mean[1]) / sigma))
            block = weight * gx[:, None] * gy[None, :]
            if np.isfinite(truncation):
                xc = 0.5 * (x_edges[ix0:ix1] + x_edges[ix0 + 1 : ix1 + 1])
                yc = 0.5 * (y_edges[iy0:iy1] + y_edges[iy0 + 1 : iy1 + 1])
                far = ((xc[:, None] - mean[0]) ** 2 + (yc[None, :] - mean[1]) ** 2) > (truncation * sigma) ** 2
                block[far] = 0.0
            raw[ix0:ix1, iy0:iy1] += block
        return normalize(raw, domain)

    def rasterize(self, domain: Domain) -> np.ndarray:
        """The normalized density raster (nx, ny) of this mixture on `domain`."""
        nx, ny = domain.shape
        h = domain.resolution
        x = domain.origin[0] + (np.arange(nx) + 0.5) * h
        y = domain.origin[1] + (np.arange(ny) + 0.5) * h
        gx = np.exp(-0.5 * ((x[None, :] - self.means[:, :1]) / self.sigmas[:, None]) ** 2)
        gy = np.exp(-0.5 * ((y[None, :] - self.means[:, 1:]) / self.sigmas[:, None]) ** 2)
        scale = self.weights / (2.0 * np.pi * self.sigmas**2)
        raw = (scale[:, None] * gx).T @ gy
        return normalize(raw, domain)


def normalize(raster: Any, domain: Domain) -> np.ndarray:
    """Mask `raster` by the domain and scale it so that Σ φ h² = 1.

    A raster whose total overflows or underflows float64 (values near 1e308 or 1e-308) is first
    divided by its largest value; only the raster's shape matters to φ."""
    raster = np.asarray(raster, dtype=np.float64)
    if raster.shape != domain.shape:
        raise ValueError(f"density raster has shape {raster.shape}, the domain's raster is {domain.shape}")
    if not np.all(np.isfinite(raster)) or np.any(raster < 0):
        raise ValueError("density raster must be finite and non-negative")
    masked = np.where(domain.mask, raster, 0.0)
    with np.errstate(over="ignore"):
        total = masked.sum() * domain.resolution**2
    if not np.isfinite(total) or 0 < total < _SAFE_TOTAL:
        masked = masked / masked.max()
        total = masked.sum() * domain.resolution**2
    if not total > 0:
        raise ValueError("density raster has zero mass inside the domain")
    return masked / total


#: Pixel edges per block of the row tables (a power of two; `TABLE_BLOCK_SHIFT` its log2).
TABLE_BLOCK_SHIFT = 4
TABLE_BLOCK = 1 << TABLE_BLOCK_SHIFT


def table_shape(nx: int, ny: int) -> tuple[int, int, int, int]:
    """The shape (ny // TABLE_BLOCK + 1, nx, TABLE_BLOCK, 4) of the row tables of an nx × ny raster."""
    return (ny // TABLE_BLOCK + 1, nx, TABLE_BLOCK, 4)


def row_tables(phi: np.ndarray, domain: Domain) -> np.ndarray:
    """Row prefix tables of φ, blocked along y: `table_shape(nx, ny)`.

    Entry [j // TABLE_BLOCK, k, j % TABLE_BLOCK] is pixel edge j of raster row k: its columns
    p < 3 hold the integral along the row of y^p φ from the row's start to edge j, column 3 holds
    φ on pixel j (0 at edge ny). The entries past edge ny are NaN: they mark the raster's end
    (`geometry` finds ny from them) and are never read as values. Blocking keeps one edge's entries
    of neighbouring rows within a few hundred bytes, so a cell's boundary, which moves little from
    one row to the next, reads memory that neighbours what it read on the row before.
    """
    phi = np.ascontiguousarray(phi, dtype=np.float64)
    tables = zero_row_tables(1, *phi.shape)[0]
    _fill_tables(phi, _pixel_moments(domain.origin[1], domain.resolution, phi.shape[1]), tables)
    return tables


def zero_row_tables(count: int, nx: int, ny: int) -> np.ndarray:
    """(count, *table_shape(nx, ny)) row tables of a zero raster, the entries past edge ny NaN (the
    raster-end mark of `row_tables`): room to fill with `row_tables` in place."""
    tables = np.zeros((count, *table_shape(nx, ny)))
    tables[:, -1, :, ny % TABLE_BLOCK + 1:] = np.nan
    return tables


def pixel_sums(phi: np.ndarray) -> np.ndarray:
    """(nx + 1, ny + 1) summed-area table of φ: [k, j] is the sum of φ over the pixels [0, k) × [0, j),
    so any rectangle of pixels sums in four look-ups (`geometry.local_maps`)."""
    sums = np.zeros((phi.shape[0] + 1, phi.shape[1] + 1))
    np.cumsum(np.cumsum(phi, axis=0), axis=1, out=sums[1:, 1:])
    return sums


@functools.lru_cache(maxsize=16)
def _pixel_moments(y0: float, h: float, ny: int) -> np.ndarray:
    """(ny, 3): ∫ y^p dy over each pixel of a row, p = 0, 1, 2."""
    edges = y0 + np.arange(ny + 1) * h
    lo, hi = edges[:-1], edges[1:]
    moments = np.stack([(hi ** (p + 1) - lo ** (p + 1)) / (p + 1) for p in range(3)], axis=-1)
    moments.flags.writeable = False
    return moments


@numba.njit(cache=True)
def _fill_tables(phi, moments, tables):
    nx, ny = phi.shape
    for k in range(nx):
        f0 = f1 = f2 = 0.0
        for j in range(ny + 1):
            block, slot = j >> TABLE_BLOCK_SHIFT, j & (TABLE_BLOCK - 1)
            value = phi[k, j] if j < ny else 0.0
            tables[block, k, slot, 0] = f0
            tables[block, k, slot, 1] = f1
            tables[block, k, slot, 2] = f2
            tables[block, k, slot, 3] = value
            if j < ny:
                f0 = f0 + value * moments[j, 0]
                f1 = f1 + value * moments[j, 1]
                f2 = f2 + value * moments[j, 2]
