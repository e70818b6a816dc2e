"""Learning-rate schedules, one registered entry each.

- ``step``: the paper's (and the public code's) StepLR, lr * gamma**epoch, stepped per epoch;
- ``cosine``: linear warm-up over ``warmup_steps``, then a cosine from lr down to
  ``lr * final_lr_ratio`` at the last step, stepped per optimizer step. Its last step can be
  brought forward during the run (``CosineTimeline.end_at``, used by a time budget): the
  cosine then goes on from where it is and still reaches its final rate at the new end.

Why cosine for short runs (measured, BENCHMARKS.md): the raw loss is a sum of Euclidean norms,
whose gradient does not shrink near the optimum, so Adam at a constant rate keeps the
scene coordinates jittering at a floor set by the rate. Overfitting one scan for 200 steps at
lr 1e-3: constant rate 0.58 m median error, cosine to zero 0.04 m.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from leader.errors import ConfigError

SCHEDULES = ("step", "cosine")


@dataclass
class CosineTimeline:
    """How far the cosine phase has gone at an optimizer step, with an end that can move.

    Progress runs linearly from ``anchor_progress`` at ``anchor_step`` to 1 at ``total``. It
    starts as (warm-up end, 0): the plain cosine from the warm-up to ``total``.
    """

    total: int
    anchor_step: int
    anchor_progress: float = 0.0

    def progress(self, step: int) -> float:
        span = max(1, self.total - self.anchor_step)
        rest = 1.0 - self.anchor_progress
        return min(1.0, self.anchor_progress + rest * (step - self.anchor_step) / span)

    def end_at(self, step: int, total: int) -> None:
        """From ``step`` on, finish the cosine at ``total`` (the rate at ``step`` is kept)."""
        if step > self.anchor_step:
            self.anchor_progress, self.anchor_step = self.progress(step), step
        self.total = total

    def state_dict(self) -> dict:
        return asdict(self)

    def load_state_dict(self, state: dict) -> None:
        self.total, self.anchor_step = int(state["total"]), int(state["anchor_step"])
        self.anchor_progress = float(state["anchor_progress"])


@dataclass(frozen=True)
class Schedule:
    """A scheduler, when it steps ("epoch" or "step"), and the cosine's timeline (if any)."""

    scheduler: torch.optim.lr_scheduler.LRScheduler
    per: str
    timeline: CosineTimeline | None = None


def cosine_factor(step: int, total: int, warmup: int, final_ratio: float,
                  timeline: CosineTimeline | None = None) -> float:
    """Multiplier of the base rate at optimizer step ``step`` (0-based) of ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    progress = (timeline or CosineTimeline(total, warmup)).progress(step)
    return final_ratio + (1.0 - final_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def make_schedule(name: str, optimizer: torch.optim.Optimizer, *, gamma: float,
                  total_steps: int, warmup_steps: int, final_ratio: float) -> Schedule:
    """The scheduler of ``name`` for a run of ``total_steps`` optimizer steps."""
    if name == "step":
        return Schedule(torch.optim.lr_scheduler.StepLR(optimizer, 1, gamma), "epoch")
    if name == "cosine":
        timeline = CosineTimeline(total_steps, warmup_steps)

        def factor(s: int) -> float:
            return cosine_factor(s, timeline.total, warmup_steps, final_ratio, timeline)

        return Schedule(torch.optim.lr_scheduler.LambdaLR(optimizer, factor), "step", timeline)
    raise ConfigError(f"schedule: expected one of {SCHEDULES}, got {name!r}")
