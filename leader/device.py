"""The torch device named by a user ('cpu', 'cuda', 'cuda:1'), checked to exist here."""

from __future__ import annotations

import torch

from leader.errors import ConfigError

DEVICE_TYPES = ("cpu", "cuda")


def resolve_device(name: str) -> torch.device:
    """``torch.device(name)``, or ConfigError when the name is malformed or the device absent."""
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError) as exc:
        raise ConfigError(f"device: expected 'cpu', 'cuda' or 'cuda:N', got {name!r}") from exc
    if device.type not in DEVICE_TYPES:
        raise ConfigError(f"device: expected one of {list(DEVICE_TYPES)} (optionally ':N'), "
                          f"got {name!r}")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"device: {name!r} asked for, but torch sees no CUDA GPU here "
                              f"(torch {torch.__version__}); use --device cpu")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ConfigError(f"device: {name!r} asked for, but only {count} CUDA device(s) "
                              "exist")
    return device


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA is asynchronous), so timings are honest."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
