"""The torch device training, DAgger, PPO and the gain sweep run on (``--device``).

`default_device` is ``"cuda"`` where torch sees a CUDA GPU, else ``"cpu"``; `resolve_device`
checks a name (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ``"mps"``, ...) against what this machine has
and refuses, with one line naming it and what is available, an unknown or unavailable device,
before any work is done. On the CPU nothing moves: a run there gives the same bits whether or not
the device is named. `device_description` is what the checkpoints record and the figures print: the
device and, for a GPU, its name.
"""

from __future__ import annotations

import argparse

import torch


def default_device() -> str:
    """``"cuda"`` when torch can use a CUDA GPU, else ``"cpu"``."""
    return "cuda" if torch.cuda.is_available() else "cpu"


def available_devices() -> list[str]:
    """The devices of this machine `resolve_device` accepts, for error messages."""
    names = ["cpu"] + [f"cuda:{index}" for index in range(torch.cuda.device_count())]
    if torch.backends.mps.is_available():
        names.append("mps")
    return names


def resolve_device(name: str | torch.device | None = None) -> torch.device:
    """The `torch.device` of `name` (None: `default_device`); `ValueError` naming the device and
    the available ones when torch does not know it or this machine does not have it."""
    name = default_device() if name is None else name
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"device {str(name)!r} is not a torch device ({error}); available: "
                         f"{', '.join(available_devices())}") from None
    if device.type == "cpu":
        return device
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count and (device.index is None or device.index < count):
            return device
    elif device.type == "mps" and torch.backends.mps.is_available():
        return device
    raise ValueError(f"device {str(name)!r} is not available on this machine; available: "
                     f"{', '.join(available_devices())}")


def device_argument(name: str) -> torch.device:
    """`resolve_device` as an argparse ``type``: a bad device is argparse's one-line error."""
    try:
        return resolve_device(name)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def device_description(device: str | torch.device) -> str:
    """``"cpu"``, or the device and its GPU's name, e.g. ``"cuda:0 (NVIDIA H100 80GB HBM3)"``."""
    device = torch.device(device)
    if device.type == "cuda":
        index = torch.cuda.current_device() if device.index is None else device.index
        return f"cuda:{index} ({torch.cuda.get_device_name(index)})"
    return str(device)


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    """``--device`` (default: `default_device`), checked at parsing (`device_argument`)."""
    parser.add_argument("--device", type=device_argument, default=None,
                        help="torch device to run the network on: cpu, cuda, cuda:1, mps, ... (default: cuda when "
                             "a CUDA GPU is available, else cpu); a run on the CPU gives the same bits whether or not "
                             "it is named")
