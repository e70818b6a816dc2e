"""Pose estimation from 3D-3D correspondences (paper Inference section).

``select_reliable`` (eq. selection) picks the correspondences, ``solve_pose`` (eq. ransac,
SC2-PCR or RANSAC) estimates T* with dst ~ T* src, ``compensate_pose`` (eq. pose_comp) undoes
the ground rectification.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.pose._arrays import as_correspondences, as_reliability
from leader.pose.compensate import compensate_pose
from leader.pose.kabsch import kabsch, kabsch_batch
from leader.pose.ransac import RansacParams, solve_ransac
from leader.pose.refine import RefineParams, refine_pose
from leader.pose.sc2pcr import SC2PCRParams, solve_sc2pcr
from leader.pose.select import (
    RELIABLE_RATIO,
    reliability_groups,
    select_reliable,
    selection_size,
    top_k_by_reliability,
)

F64 = NDArray[np.float64]

# name -> (solver, its params type)
SOLVERS: dict[str, tuple[Callable[..., F64], type]] = {
    "sc2pcr": (solve_sc2pcr, SC2PCRParams),
    "ransac": (solve_ransac, RansacParams),
}


def solve_pose(
    local_xyz: Any,
    world_xyz: Any,
    method: str = "sc2pcr",
    reliability: Any = None,
    params: SC2PCRParams | RansacParams | None = None,
) -> F64:
    """Rigid T* (4, 4 float64) with world ~ T* local, robust to outliers (eq. ransac).

    local_xyz, world_xyz: (N, 3) numpy arrays or torch tensors, N >= 3.
    method: a key of ``SOLVERS``; params: that solver's params dataclass (defaults if None).
    reliability: optional (N,) scores; SC2-PCR keeps the most reliable when N exceeds its cap.
    Raises PoseError on invalid or degenerate input, or when no pose has enough support.
    """
    if method not in SOLVERS:
        raise PoseError(f"method: unknown solver {method!r}, expected one of {sorted(SOLVERS)}")
    solver, params_type = SOLVERS[method]
    if params is not None and not isinstance(params, params_type):
        raise PoseError(
            f"params: method {method!r} takes {params_type.__name__}, got {type(params).__name__}"
        )
    src_n3, dst_n3 = as_correspondences(local_xyz, world_xyz)
    u_n = None if reliability is None else as_reliability(reliability, len(src_n3))
    return solver(src_n3, dst_n3, u_n, params)


__all__ = [
    "RELIABLE_RATIO",
    "SOLVERS",
    "RansacParams",
    "RefineParams",
    "SC2PCRParams",
    "compensate_pose",
    "kabsch",
    "kabsch_batch",
    "refine_pose",
    "reliability_groups",
    "select_reliable",
    "selection_size",
    "solve_pose",
    "top_k_by_reliability",
]
