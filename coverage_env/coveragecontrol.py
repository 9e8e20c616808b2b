"""CoverageControl's task as a `CoverageConfig` preset: every value and where it comes from.

CoverageControl (KumarRobotics, https://github.com/KumarRobotics/CoverageControl, GPL-3.0; never
a dependency of this project) defines its environment by the C++ class ``Parameters``
(``cppsrc/core/include/CoverageControl/parameters.h`` at tag v1.3.1, the version on PyPI as
``coverage-control==1.3.1``). Its LPAC evaluation (Agarwal et al., "LPAC: Learnable
Perception-Action-Communication Loops with Applications to Coverage Control", 2024) runs its
controllers for ``NumSteps = 600`` steps (``params/eval.toml``).

=====================  ===========================  =========================================
CoverageConfig field   value                        CoverageControl 1.3.1 source
=====================  ===========================  =========================================
width, length          1024, 1024                   ``pWorldMapSize = 1024`` x ``pResolution``
resolution             1.0                          ``pResolution = 1.0``
n_robots               32                           ``pNumRobots = 32``
n_peaks                32                           ``pNumGaussianFeatures = 32``
sigma_range            (40, 50)                     ``pMinSigma = 40``, ``pMaxSigma = 50``
peak_range             (6, 10)                      ``pMinPeak = 6``, ``pMaxPeak = 10``
truncation             2                            ``pTruncationBND = 2``
sensor, sensor_size    "square", 64                 ``pSensorSize = 64`` ("square sensor FOV")
comm_radius            128                          ``pCommunicationRange = 128``
max_speed              5 per step                   ``pMaxRobotSpeed = 5`` x ``pTimeStep = 1``
memory                 True                         ``pUpdateRobotMap = true`` (robot maps)
unknown_importance     0.0                          ``pUnknownImportance = 0.5`` is applied only
                                                    with ``pRobotMapUseUnknownImportance``,
                                                    default false: unexplored pixels are 0
local_map_size         256                          ``pLocalMapSize = 256``
start                  "uniform"                    robots uniform in [0, ``pRobotInitDist``]²,
                                                    ``pRobotInitDist = 1024``
max_cycles             600                          ``NumSteps = 600`` (``params/eval.toml``)
=====================  ===========================  =========================================

Normalization. CoverageControl scales its raster M so that its largest pixel is ``pNorm = 1``
(``WorldIDF::GenerateMapCPU``); ours is φ = M / (Σ M h²), so that ∫φ = 1 stays the reward's
scale. CoverageControl's ``GetObjectiveValue()`` (Σ over pixels of M ||p_i - q||² in each Voronoi
cell) is therefore ``-J · M.sum() · h²`` (h = 1 here), with J our coverage reward;
`coveragecontrol_cost` does this conversion. Ratios of costs (what LPAC reports) need none.

Differences, on purpose: our world is seeded (a `numpy.random.Generator` per episode) where
CoverageControl seeds ``std::mt19937`` from ``std::random_device``; positions are clipped to
[0, 1024] (CoverageControl keeps them kLargeEps inside); the cost integrates the raster exactly
over each cell's rows instead of labelling pixel centres.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: CoverageControl release the values below are taken from.
VERSION = "1.3.1"

#: CoverageConfig fields of ``coverage_env/CoverageControl-v0`` (see the table above).
FIELDS: dict[str, Any] = {
    "width": 1024.0,
    "length": 1024.0,
    "resolution": 1.0,
    "n_robots": 32,
    "n_peaks": 32,
    "sigma_range": (40.0, 50.0),
    "peak_range": (6.0, 10.0),
    "truncation": 2.0,
    "sensor": "square",
    "sensor_size": 64.0,
    "comm_radius": 128.0,
    "max_speed": 5.0,
    "memory": True,
    "unknown_importance": 0.0,
    "local_map_size": 256.0,
    "start": "uniform",
    "max_cycles": 600,
}

def coveragecontrol_fields() -> dict[str, Any]:
    """A fresh copy of `FIELDS`."""
    return dict(FIELDS)


def coveragecontrol_cost(reward: Any, raster: np.ndarray, resolution: float = 1.0) -> np.ndarray:
    """CoverageControl's ``GetObjectiveValue()`` from our reward J (any shape) on the world whose
    CoverageControl raster (M, any scale) is `raster`: ``-J · M.sum() · h²``."""
    return -np.asarray(reward, dtype=np.float64) * float(np.asarray(raster, dtype=np.float64).sum()) * resolution**2
