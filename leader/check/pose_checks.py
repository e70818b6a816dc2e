"""Checks of a sequence's ground truth: NaN rows, timestamp order, rotations, motion."""

from __future__ import annotations

import numpy as np

from leader.check.findings import Finding, Severity, finding
from leader.check.inventory import CheckContext, GroundTruth, SequenceData
from leader.data.formats.base import rotation_errors
from leader.geometry.se3 import relative_rotvecs


def _gt(seq: SequenceData) -> GroundTruth | None:
    gt = seq.ground_truth
    return gt if gt is not None and len(gt.timestamps_n) else None


def check_pose_rows(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Row count and time span (info); rows with NaN or infinity (error)."""
    if seq.ground_truth is None:
        return []
    gt = seq.ground_truth
    ts = gt.timestamps_n
    if not len(ts):
        return [finding("pose_rows", Severity.ERROR, "ground-truth file holds no pose",
                        sequence=seq.name, path=gt.path)]
    span_s = float(ts.max() - ts.min()) / 1e6
    step_s = float(np.median(np.diff(np.sort(ts)))) / 1e6 if len(ts) > 1 else float("nan")
    out = [finding("pose_rows", Severity.INFO, f"{len(ts)} poses over {span_s:.1f} s "
                   f"(median step {step_s:.3f} s)", sequence=seq.name, path=gt.path,
                   count=len(ts), values={"poses": len(ts), "span_s": span_s,
                                          "median_step_s": step_s})]
    bad = ~gt.finite_n
    if bad.any():
        rows = np.flatnonzero(bad)
        out.append(finding("pose_rows", Severity.ERROR,
                           f"{bad.sum()} pose rows hold NaN or infinity (first at row "
                           f"{rows[0]})", sequence=seq.name, path=gt.path, frames=ts[rows]))
    return out


def check_timestamps(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Duplicated and decreasing ground-truth timestamps (errors)."""
    gt = _gt(seq)
    if gt is None:
        return []
    ts = gt.timestamps_n
    out = []
    values, counts = np.unique(ts, return_counts=True)
    dup = values[counts > 1]
    if dup.size:
        out.append(finding("timestamps", Severity.ERROR,
                           f"{dup.size} timestamps appear more than once (first {dup[0]})",
                           sequence=seq.name, path=gt.path, frames=dup))
    back = np.flatnonzero(np.diff(ts) < 0) + 1
    if back.size:
        out.append(finding("timestamps", Severity.ERROR,
                           f"{back.size} timestamps are smaller than the one before (first at "
                           f"row {back[0]})", sequence=seq.name, path=gt.path, frames=ts[back]))
    return out


def check_rotations(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Rotations that are not orthonormal with determinant 1 (error)."""
    gt = _gt(seq)
    if gt is None:
        return []
    ok = gt.finite_n
    err = rotation_errors(gt.poses_n44[ok, :3, :3])
    bad = err > ctx.config.rotation_tol
    if not bad.any():
        return []
    return [finding("rotations", Severity.ERROR,
                    f"{bad.sum()} rotations are not orthonormal (worst error {err.max():.3g}, "
                    f"tolerance {ctx.config.rotation_tol:g})", sequence=seq.name, path=gt.path,
                    frames=gt.timestamps_n[ok][bad])]


def _ordered(gt: GroundTruth) -> tuple[np.ndarray, np.ndarray]:
    """Finite rows with unique timestamps, in time order (what motion is measured on)."""
    ok = np.flatnonzero(gt.finite_n)
    ts, first = np.unique(gt.timestamps_n[ok], return_index=True)
    return ts, gt.poses_n44[ok[first]]


def check_motion(ctx: CheckContext, seq: SequenceData) -> list[Finding]:
    """Speed and turn-rate outliers between consecutive poses (warnings): jumps in the track."""
    gt = _gt(seq)
    if gt is None:
        return []
    ts, poses = _ordered(gt)
    if len(ts) < 2:
        return []
    dt_s = np.diff(ts) / 1e6
    speed = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1) / dt_s
    turn = np.degrees(np.linalg.norm(relative_rotvecs(poses[:-1, :3, :3], poses[1:, :3, :3]),
                                     axis=1)) / dt_s
    out = [finding("motion", Severity.INFO, f"speed median {np.median(speed):.2f} m/s, max "
                   f"{speed.max():.2f} m/s; turn rate max {turn.max():.1f} deg/s",
                   sequence=seq.name, path=gt.path,
                   values={"speed_median_mps": float(np.median(speed)),
                           "speed_max_mps": float(speed.max()),
                           "turn_rate_max_dps": float(turn.max())})]
    for name, rate, limit, unit in (("speed", speed, ctx.config.max_speed_mps, "m/s"),
                                    ("turn rate", turn, ctx.config.max_turn_rate_dps, "deg/s")):
        jump = np.flatnonzero(rate > limit)
        if jump.size:
            out.append(finding("motion", Severity.WARNING,
                               f"{jump.size} steps exceed a {name} of {limit:g} {unit} (max "
                               f"{rate.max():.1f}): jumps in the pose track", sequence=seq.name,
                               path=gt.path, frames=ts[jump + 1]))
    return out
