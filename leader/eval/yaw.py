"""Yaw study: how predictions change when a scan is turned about z.

Turns by multiples of 16 azimuth bins (the encoder stride) are exact symmetries of the
network; any other angle re-grids the voxels. This measures, not assumes, the change: the pose
against the exactly rotated pose, and the scene-coordinate residuals against a reference pose
(the ground truth when given, else the un-turned prediction), turned along with the scan.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from leader.eval.perturb import turn_yaw
from leader.geometry.se3 import invert, pose_error, transform
from leader.relocalizer import Prediction, Relocalizer


@dataclass(frozen=True)
class YawRow:
    angle_deg: float
    pose_translation_change_m: float
    pose_rotation_change_deg: float
    residual_median_m: float  # |scene coordinate - T_ref local point|, turned scan
    residual_p90_m: float
    base_residual_median_m: float  # the same for the un-turned scan
    selected_residual_median_m: float  # over the voxels the solver used (select_ratio)

    def as_dict(self) -> dict:
        return asdict(self)


def scene_residuals(pred: Prediction, T_ref_44: np.ndarray) -> np.ndarray:
    """Distances of the predicted scene coordinates from the reference pose's mapping."""
    T_rect = T_ref_44 @ invert(pred.T_plane)  # rectified local frame -> world
    return np.linalg.norm(pred.scene_coords - transform(T_rect, pred.local_points), axis=1)


def yaw_study(reloc: Relocalizer, points_xyzi: ArrayLike, angles_deg: ArrayLike,
              T_gt_44: ArrayLike | None = None) -> list[YawRow]:
    """One :class:`YawRow` per angle, all against the same un-turned prediction."""
    base = reloc.predict(points_xyzi)
    T_ref = base.pose if T_gt_44 is None else np.asarray(T_gt_44, dtype=np.float64)
    base_res = float(np.median(scene_residuals(base, T_ref)))
    rows = []
    for angle in np.asarray(angles_deg, dtype=np.float64):
        turned, A_44 = turn_yaw(points_xyzi, np.deg2rad(angle))
        back = invert(A_44)
        moved = reloc.predict(turned)
        dt, dr = pose_error(moved.pose, base.pose @ back)
        res = scene_residuals(moved, T_ref @ back)
        rows.append(YawRow(float(angle), dt, dr, float(np.median(res)),
                           float(np.quantile(res, 0.9)), base_res,
                           float(np.median(res[moved.selected]))))
    return rows
