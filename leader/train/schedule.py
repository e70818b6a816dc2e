"""Learning-rate schedules, one registered entry each.

- ``step``: the paper's (and the public code's) StepLR, lr * gamma**epoch, stepped per epoch;
- ``cosine``: linear warm-up over ``warmup_steps``, then a cosine from lr down to
  ``lr * final_lr_ratio`` at the last step, stepped per optimizer step.

Why cosine for short runs (measured, BENCHMARKS.md): the raw loss is a sum of Euclidean norms,
whose gradient does not shrink near the optimum, so Adam at a constant rate keeps the
scene coordinates jittering at a floor set by the rate. Overfitting one scan for 200 steps at
lr 1e-3: constant rate 0.58 m median error, cosine to zero 0.04 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from leader.errors import ConfigError

SCHEDULES = ("step", "cosine")


@dataclass(frozen=True)
class Schedule:
    """A scheduler and when it steps ("epoch" or "step")."""

    scheduler: torch.optim.lr_scheduler.LRScheduler
    per: str


def cosine_factor(step: int, total: int, warmup: int, final_ratio: float) -> float:
    """Multiplier of the base rate at optimizer step ``step`` (0-based) of ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return final_ratio + (1.0 - final_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def make_schedule(name: str, optimizer: torch.optim.Optimizer, *, gamma: float,
                  total_steps: int, warmup_steps: int, final_ratio: float) -> Schedule:
    """The scheduler of ``name`` for a run of ``total_steps`` optimizer steps."""
    if name == "step":
        return Schedule(torch.optim.lr_scheduler.StepLR(optimizer, 1, gamma), "epoch")
    if name == "cosine":
        def factor(s: int) -> float:
            return cosine_factor(s, total_steps, warmup_steps, final_ratio)

        return Schedule(torch.optim.lr_scheduler.LambdaLR(optimizer, factor), "step")
    raise ConfigError(f"schedule: expected one of {SCHEDULES}, got {name!r}")
