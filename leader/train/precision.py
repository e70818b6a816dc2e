"""Precision of training: fp32 (default), bf16 autocast (``--precision bf16``, meant for CUDA)
or fp64 (weights and activations in float64: reference runs and equivalence checks).

bf16 keeps float32's exponent range, so no loss scaling is needed. The sparse convolutions
run on autocast's bf16 inputs; BatchNorm statistics, the loss and the weights stay float32.
"""

from __future__ import annotations

import torch

from leader.errors import ConfigError

PRECISIONS = ("fp32", "bf16", "fp64")


def check_precision(precision: str) -> None:
    if precision not in PRECISIONS:
        raise ConfigError(f"precision: expected one of {PRECISIONS}, got {precision!r}")


def autocast(device: torch.device, precision: str) -> torch.autocast:
    """bf16 autocast on ``device`` when ``precision`` is "bf16", else a disabled one."""
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16")


def weight_dtype(precision: str) -> torch.dtype:
    return torch.float64 if precision == "fp64" else torch.float32


def full(x: torch.Tensor) -> torch.Tensor:
    """``x`` in at least float32 (autocast's half-width results for sums and losses)."""
    return x.float() if x.dtype in (torch.bfloat16, torch.float16) else x
