"""Optional dependencies: `require` imports one, or says which extra of ours installs it."""

from __future__ import annotations

import importlib
from types import ModuleType

from gymnasium.error import DependencyNotInstalled

#: The pip extra of coverage_env that installs each optional top-level module.
EXTRAS = {
    "torch": "gnn",
    "pygame": "render",
    "imageio": "render",
    "stable_baselines3": "sb3",
    "supersuit": "sb3",
    "torchrl": "torchrl",
    "tensordict": "torchrl",
    "ray": "ray",
    "benchmarl": "benchmarl",
}


class MissingExtra(DependencyNotInstalled, ImportError):
    """An optional dependency is absent (an `ImportError`, and Gymnasium's `DependencyNotInstalled`)."""


def require(module: str) -> ModuleType:
    """Import `module`, or raise `MissingExtra` naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as error:
        extra = EXTRAS[module.split(".")[0]]
        raise MissingExtra(
            f'{module} is not installed; this part of coverage_env needs it: pip install "coverage_env[{extra}]"'
        ) from error
