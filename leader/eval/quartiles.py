"""Poses from each reliability group alone (supplementary Table S3).

Every frame is relocalized once; its correspondences are split by descending reliability into
``parts`` groups (group 0 the most reliable), and the pose is solved from each group alone.
Per group: the pose errors over frames and the median scene-coordinate error (distance of the
predicted scene coordinates from where the ground truth puts their voxels).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from leader.data.sequence import Frame
from leader.data.specs import DatasetSpec
from leader.errors import PoseError
from leader.eval.metrics import PoseMetrics, compute_metrics
from leader.eval.yaw import scene_residuals
from leader.geometry.se3 import pose_error
from leader.pose import reliability_groups
from leader.relocalizer import Relocalizer


@dataclass(frozen=True)
class GroupResult:
    """One reliability group over all frames."""

    group: int  # 0: the most reliable
    parts: int
    metrics: PoseMetrics
    median_scene_error_m: float  # median over frames of the group's per-frame median

    @property
    def label(self) -> str:
        lo, hi = 100 * self.group // self.parts, 100 * (self.group + 1) // self.parts
        tag = " (highest)" if self.group == 0 else " (lowest)" if self.group == self.parts - 1 \
            else ""
        return f"{lo}-{hi}%{tag}"

    def as_dict(self) -> dict:
        return {"group": self.group, "label": self.label, "metrics": self.metrics.as_dict(),
                "median_scene_error_m": self.median_scene_error_m}


def _frame_groups(reloc: Relocalizer, xyzi, T_gt, parts: int) -> list[tuple[float, float, float]]:
    """(position error, rotation error, median scene error) of each group of one frame."""
    try:
        pred = reloc.predict(xyzi)
    except PoseError:  # no pose from the reliable half: count every group as failed
        return [(np.inf, np.inf, np.nan)] * parts
    residual_m = scene_residuals(pred, T_gt)
    rows = []
    for idx in reliability_groups(pred.reliability, parts):
        try:
            t_err, r_err = pose_error(reloc.solve_subset(pred, idx), T_gt)
        except PoseError:
            t_err = r_err = np.inf
        rows.append((t_err, r_err, float(np.median(residual_m[idx]))))
    return rows


def reliability_group_study(reloc: Relocalizer, spec: DatasetSpec, frames: Sequence[Frame],
                            parts: int = 4, progress: bool = True) -> list[GroupResult]:
    """One :class:`GroupResult` per reliability group (Table S3 with ``parts = 4``)."""
    per_frame = []
    for f in tqdm(frames, desc="quartiles", unit="scan", disable=not progress):
        scan = spec.read_scan(f.path)
        per_frame.append(_frame_groups(reloc, np.column_stack([scan.points, scan.intensity]),
                                       f.pose_44, parts))
    table = np.array(per_frame, dtype=np.float64).reshape(len(frames), parts, 3)
    return [GroupResult(g, parts, compute_metrics(table[:, g, 0], table[:, g, 1]),
                        _nan_median(table[:, g, 2])) for g in range(parts)]


def _nan_median(values) -> float:
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if len(finite) else float("nan")
