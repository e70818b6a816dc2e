"""Pose-stats files of the SGLoc release: row 1 the mean, row 2 the std of training translations.

The reference subtracts only the mean. The std is numpy's default population std (ddof=0); the
shipped files cannot tell ddof=0 from ddof=1 apart (they differ by ~1e-5 relative at ~1e5 rows).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from leader.data.formats.base import F64, PathLike, as_poses, format_error
from leader.io import atomic_write_text


class PoseStats(NamedTuple):
    """Mean and std (3,) of the training translations, float64."""

    mean: F64
    std: F64


def read_pose_stats(path: PathLike) -> PoseStats:
    """Read the two rows of three numbers."""
    rows = [ln.split() for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip()]
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError as exc:
        raise format_error(path, "rows", "two rows of three numbers (mean, std)", rows) from exc
    if values.shape != (2, 3) or not np.all(np.isfinite(values)):
        raise format_error(path, "rows", "two rows of three finite numbers (mean, std)",
                           f"shape {values.shape}")
    if np.any(values[1] < 0):
        raise format_error(path, "row 2 (std)", "non-negative values", values[1].tolist())
    return PoseStats(values[0], values[1])


def write_pose_stats(path: PathLike, stats: PoseStats | tuple[ArrayLike, ArrayLike]) -> None:
    """Write mean and std rows with repr precision (exact round trip)."""
    mean, std = (np.asarray(v, dtype=np.float64) for v in stats)
    if mean.shape != (3,) or std.shape != (3,) or np.any(std < 0):
        raise format_error(path, "stats", "mean (3,) and non-negative std (3,)",
                           f"{mean.shape}, {std.shape}")
    atomic_write_text(path, "".join(" ".join(repr(float(v)) for v in row) + "\n"
                                    for row in (mean, std)))


def compute_pose_stats(train_poses: Iterable[ArrayLike], *, ddof: int = 0) -> PoseStats:
    """Mean and std of the translations of all training poses ((N_i, 4, 4) arrays), float64."""
    t_n3 = np.concatenate([as_poses(p, None, "training poses")[:, :3, 3] for p in train_poses])
    if len(t_n3) <= ddof:
        raise format_error(None, "training poses", f"more than {ddof} poses", len(t_n3))
    return PoseStats(t_n3.mean(axis=0), t_n3.std(axis=0, ddof=ddof))
