"""Versioned entry points of the coverage environment (PettingZoo convention).

=============  ==========================================================
``parallel_env``  `CoverageEnv`, the PettingZoo `ParallelEnv`
``raw_env``       the AEC form of it (`parallel_to_aec`)
``env``           ``raw_env`` wrapped in PettingZoo's `OrderEnforcingWrapper`
=============  ==========================================================
"""

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec

from coverage_env.env import CoverageEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**kwargs):
    """The `CoverageEnv` with `CoverageConfig` fields (and `render_mode`) as keywords."""
    return CoverageEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC form of `parallel_env`."""
    return parallel_to_aec(CoverageEnv(**kwargs))


def env(**kwargs):
    """The AEC env with PettingZoo's order checks."""
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))
