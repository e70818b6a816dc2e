"""Azimuth phase alignment: exact yaw equivariance for every angle (beyond the paper).

The cyclic encoder commutes exactly with azimuth shifts by whole multiples of its stride (16
bins = 5.625 deg at L_x = 1024); any other turn re-grids the voxels. Alignment removes the
sub-grid part of every turn before voxelization: the rectified scan is turned about z so that
its *canonical azimuth* lands on a multiple of the grid step. The canonical azimuth is the
direction of the horizontal centroid of the points, ``atan2(sum y, sum x)`` (the range-weighted
mean direction ``sum r e^{i phi}``), which turns with the scan: a scan turned by any theta then
aligns to the same scan up to a whole number of grid steps, which the encoder maps exactly.
The turn is folded into ``T_plane`` (raw -> rectified), so targets and pose compensation
(eq. pose_comp) need nothing else.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import GeometryError
from leader.geometry.se3 import as_points, make_pose, rot_z

F64 = NDArray[np.float64]


def canonical_azimuth(points_n3: ArrayLike) -> float:
    """Direction (rad) of the horizontal centroid: turns exactly with the points about z."""
    pts_n3 = as_points(points_n3, "points_n3")
    sx, sy = (float(v) for v in pts_n3[:, :2].sum(axis=0))
    if sx == 0.0 and sy == 0.0:
        raise GeometryError("points_n3: the horizontal centroid is at the origin (no azimuth)")
    return math.atan2(sy, sx)


def phase_offset(points_n3: ArrayLike, step_rad: float) -> float:
    """The sub-grid part delta in [0, step) of the canonical azimuth."""
    if not step_rad > 0:
        raise GeometryError(f"step_rad: expected > 0, got {step_rad}")
    return math.fmod(canonical_azimuth(points_n3) % (2 * math.pi), step_rad)


def align_phase(points_n3: ArrayLike, step_rad: float) -> tuple[F64, F64]:
    """Turn points by -delta about z: (aligned points, the 4x4 turn applied)."""
    pts_n3 = as_points(points_n3, "points_n3")
    if pts_n3.shape[0] == 0:
        return pts_n3.copy(), np.eye(4)
    R_33 = rot_z(-phase_offset(pts_n3, step_rad))
    return pts_n3 @ np.ascontiguousarray(R_33.T), make_pose(R_33, np.zeros(3))
