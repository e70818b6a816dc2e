"""Reliability-based correspondence selection (paper eq. selection)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.pose._arrays import to_numpy

I64 = NDArray[np.int64]

# Eq. selection's share of the correspondences the solver keeps: the most reliable half.
RELIABLE_RATIO = 0.5


def _as_scores(u: Any) -> NDArray[np.float64]:
    u_n = to_numpy(u, "u_n").astype(np.float64, copy=False)
    if u_n.ndim != 1:
        raise PoseError(f"u_n: expected a 1-D reliability vector, got shape {u_n.shape}")
    if not np.isfinite(u_n).all():
        raise PoseError("u_n: contains NaN or infinite reliability values")
    return u_n


def top_k_by_reliability(u_n: Any, k: int) -> I64:
    """Indices of the ``k`` largest ``u``, by descending u, ties by ascending index.

    ``k`` is clipped to [0, N]. The order is deterministic (a stable sort of -u).
    """
    u = _as_scores(u_n)
    if k < 0:
        raise PoseError(f"k: expected a non-negative count, got {k}")
    order = np.argsort(-u, kind="stable")
    return order[: min(k, len(u))].astype(np.int64)


def selection_size(n: int, ratio: float = RELIABLE_RATIO, min_points: int = 50) -> int:
    """k = max(min(min_points, N), int(ratio * N)), the public code's reading of eq. selection."""
    return max(min(min_points, n), int(ratio * n))


def select_reliable(u_n: Any, ratio: float = RELIABLE_RATIO, min_points: int = 50) -> I64:
    """Indices of the most reliable correspondences, paper eq. (selection).

    Keeps the top ``int(ratio * N)`` points by reliability ``u``, but at least ``min_points``
    (all points when fewer than ``min_points`` exist). Sorted by descending ``u``, ties by
    ascending index, so the result is deterministic.
    """
    if not 0.0 < ratio <= 1.0:
        raise PoseError(f"ratio: expected a value in (0, 1], got {ratio}")
    if min_points < 0:
        raise PoseError(f"min_points: expected a non-negative count, got {min_points}")
    u = _as_scores(u_n)
    return top_k_by_reliability(u, selection_size(len(u), ratio, min_points))


def reliability_groups(u_n: Any, parts: int = 4) -> list[I64]:
    """Indices split into ``parts`` groups of (nearly) equal size by descending reliability.

    Group 0 holds the most reliable points (supplementary Table S3: 0-25 % "highest"), the last
    the least; within a group the order is that of :func:`top_k_by_reliability`.
    """
    if parts < 1:
        raise PoseError(f"parts: expected >= 1, got {parts}")
    u = _as_scores(u_n)
    return list(np.array_split(top_k_by_reliability(u, len(u)), parts))
