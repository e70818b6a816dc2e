"""Stop a run at the first non-finite loss or gradient, before the optimizer steps.

Nothing is saved on the way out, so the state on disk stays the last good one (the end of the
previous epoch, or the last ``checkpoint_every`` save) and a rerun resumes from there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch

from leader.errors import TrainingError


def check_loss(loss: float, step: int, epoch: int, names: Sequence[str]) -> None:
    """Raise when the (global) batch loss is NaN or infinite."""
    if not math.isfinite(loss):
        raise TrainingError(_message(f"loss is {loss}", step, epoch, names))


def check_gradients(params: Iterable[torch.nn.Parameter], step: int, epoch: int,
                    names: Sequence[str], max_norm: float = 0.0) -> float:
    """Raise when any gradient holds a NaN or an infinity; return the global L2 norm of all
    gradients, after scaling them down to ``max_norm`` when it is > 0 and exceeded (the
    usual norm clipping: the direction of the step is kept, only its length is bounded)."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return 0.0
    norm = float(torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads))))
    if not math.isfinite(norm):
        raise TrainingError(_message("a gradient is not finite", step, epoch, names))
    if max_norm > 0 and norm > max_norm:
        torch._foreach_mul_(grads, max_norm / norm)
    return norm


def _message(what: str, step: int, epoch: int, names: Sequence[str]) -> str:
    shown = ", ".join(names[:32]) + (f", ... ({len(names)} in all)" if len(names) > 32 else "")
    return (f"training stopped at step {step} (epoch {epoch + 1}): {what}; the batch's scans: "
            f"{shown}. Nothing was saved for this step: the last good state is kept.")
