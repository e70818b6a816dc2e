"""Inverse compensation of the ground-plane rectification (paper eq. pose_comp)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from leader.errors import PoseError
from leader.geometry.se3 import is_rotation
from leader.pose._arrays import to_numpy

F64 = NDArray[np.float64]


def _as_rigid(T: Any, name: str) -> F64:
    T_44 = to_numpy(T, name).astype(np.float64)
    if T_44.shape != (4, 4):
        raise PoseError(f"{name}: expected a (4, 4) pose, got shape {T_44.shape}")
    if not np.isfinite(T_44).all():
        raise PoseError(f"{name}: contains NaN or infinite values")
    if not is_rotation(T_44[:3, :3], tol=1e-6) or not np.allclose(T_44[3], [0, 0, 0, 1]):
        raise PoseError(f"{name}: not a rigid transform (rotation block or last row invalid)")
    return T_44


def compensate_pose(T_star_44: Any, T_plane_44: Any) -> F64:
    """Sensor pose from the pose solved in the rectified frame (the paper's eq. pose_comp).

    ``T_plane_44`` is the rectification of supplementary eq. rectify, p_rect = T_plane p_raw;
    ``T_star_44`` maps rectified local points to the world (eq. ransac). Hence
    world = T* p_rect = (T* . T_plane) p_raw, and the result is T* . T_plane, which is also what
    the authors' public code does (T_final = T @ T_corr). Eq. pose_comp prints T* . T_plane^-1:
    that is the same composition only if its T_plane denotes the inverse map (rectified -> raw).
    """
    T_star = _as_rigid(T_star_44, "T_star_44")
    T_plane = _as_rigid(T_plane_44, "T_plane_44")
    return T_star @ T_plane
