"""Cylindrical projection of rectified points (paper eq. geo_proj) and its inverse (eq. inv_proj).

Projected coordinates are ``(x^p, y^p, z^p) = (s * atan2(y, x), sqrt(x^2 + y^2), z)`` in metres:
azimuth scaled by ``s`` (metres per radian), horizontal range, height. A yaw rotation of the
input by ``phi`` becomes a translation of ``x^p`` by ``s * phi``. ``atan2`` returns angles in
(-pi, pi], so ``x^p`` lies in (-pi s, pi s]; voxelization wraps the azimuth index to [0, L_x).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import GeometryError
from leader.geometry.se3 import as_points

F64 = NDArray[np.float64]


def _check_scale(scale: float) -> float:
    if not (np.isfinite(scale) and scale > 0):
        raise GeometryError(f"scale: expected a finite value > 0, got {scale}")
    return float(scale)


def project(points_n3: ArrayLike, scale: float) -> F64:
    """Eq. geo_proj: Cartesian (x, y, z) -> (s * atan2(y, x), sqrt(x^2 + y^2), z), float64."""
    pts_n3 = as_points(points_n3, "points_n3")
    s = _check_scale(scale)
    proj_n3 = np.empty_like(pts_n3)
    proj_n3[:, 0] = s * np.arctan2(pts_n3[:, 1], pts_n3[:, 0])
    proj_n3[:, 1] = np.hypot(pts_n3[:, 0], pts_n3[:, 1])
    proj_n3[:, 2] = pts_n3[:, 2]
    return proj_n3


def unproject(proj_n3: ArrayLike, scale: float) -> F64:
    """Eq. inv_proj: (x^q, y^q, z^q) -> (y^q cos(x^q / s), y^q sin(x^q / s), z^q), float64.

    Valid for any azimuth value (wrapped to [0, 2 pi s) or not): cos and sin are periodic.
    """
    q_n3 = as_points(proj_n3, "proj_n3")
    s = _check_scale(scale)
    angle_n = q_n3[:, 0] / s
    pts_n3 = np.empty_like(q_n3)
    pts_n3[:, 0] = q_n3[:, 1] * np.cos(angle_n)
    pts_n3[:, 1] = q_n3[:, 1] * np.sin(angle_n)
    pts_n3[:, 2] = q_n3[:, 2]
    return pts_n3


def range_filter(points_n3: ArrayLike, min_range: float, max_range: float) -> NDArray[np.bool_]:
    """Mask of points with ``min_range < |p| < max_range`` (strict, 3D Euclidean norm).

    The authors' code keeps 1 m < |p| < 100 m with the full 3D norm, not the horizontal range.
    """
    pts_n3 = as_points(points_n3, "points_n3")
    if not 0 <= min_range < max_range:
        raise GeometryError(
            f"min_range/max_range: expected 0 <= min < max, got {min_range}, {max_range}"
        )
    norm_n = np.linalg.norm(pts_n3, axis=1)
    return (norm_n > min_range) & (norm_n < max_range)
