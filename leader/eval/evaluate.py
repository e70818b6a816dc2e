"""The per-frame evaluation loop: relocalize every test scan, compare with ground truth, write
per-frame errors, a summary and trajectory plots."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from leader.data.sequence import Frame
from leader.data.specs import DatasetSpec
from leader.errors import PoseError
from leader.eval.metrics import PoseMetrics, compute_metrics, planar_errors
from leader.eval.plots import (
    plot_error_by_range,
    plot_error_by_reliability,
    plot_error_cdf,
    plot_error_histogram,
    plot_trajectory,
)
from leader.eval.scene import (
    RangeBand,
    best_half_median,
    errors_by_range,
    reliable_half_median,
)
from leader.eval.yaw import scene_residuals
from leader.geometry.se3 import matrix_to_quaternion, pose_error
from leader.io import atomic_write_text
from leader.pose import top_k_by_reliability
from leader.relocalizer import Relocalizer

ScanTransform = Callable[[NDArray[np.float64], Frame], NDArray[np.float64]]
#: The stages of Relocalizer.predict timed separately (errors.csv columns <stage>_ms).
TIMED_STAGES = ("preprocess", "network", "select", "solve")


@dataclass(frozen=True)
class FrameResult:
    sequence: str
    timestamp: int
    translation_error_m: float
    rotation_error_deg: float
    pose: NDArray[np.float64]  # NaN when the solver failed
    time_ms: float
    # Median distance of the selected (reliable) scene coordinates from where the ground
    # truth puts their voxels: what the solver had to work with.
    selected_residual_m: float = float("nan")
    xy_error_m: float = float("nan")  # position error in the xy plane (inf: failed)
    yaw_error_deg: float = float("nan")  # |yaw difference| (inf: failed)
    timings_ms: dict[str, float] = field(default_factory=dict)  # per TIMED_STAGES

    # Every voxel's scene-coordinate error, by descending reliability (for the figures), and
    # its horizontal range from the sensor in the same order.
    scene_errors_m: NDArray[np.float32] | None = None
    scene_ranges_m: NDArray[np.float32] | None = None

    @property
    def quaternion_wxyz(self) -> NDArray[np.float64]:
        """The predicted rotation as a unit quaternion (w, x, y, z), w >= 0 (NaN: failed)."""
        if not np.all(np.isfinite(self.pose)):
            return np.full(4, np.nan)
        return matrix_to_quaternion(self.pose[:3, :3])


@dataclass
class EvalReport:
    frames: list[FrameResult]
    overall: PoseMetrics
    per_sequence: dict[str, PoseMetrics]

    @property
    def median_selected_residual_m(self) -> float:
        """Median over frames of each frame's median selected residual (NaN: none solved)."""
        vals = [r.selected_residual_m for r in self.frames if np.isfinite(r.selected_residual_m)]
        return float(np.median(vals)) if vals else float("nan")

    @property
    def median_reliable_half_residual_m(self) -> float:
        """Median over frames of the median residual of each frame's most reliable half (eq.
        selection at the paper's ratio), whichever share the solver got (NaN: none solved)."""
        return reliable_half_median(self.scene_errors())

    @property
    def median_best_half_residual_m(self) -> float:
        """The same for each frame's half of lowest errors: what a perfect ranking would give,
        so the gap to :attr:`median_reliable_half_residual_m` is what the ranking loses."""
        return best_half_median(self.scene_errors())

    def scene_errors(self) -> list[NDArray[np.float32]]:
        """Each solved frame's voxel errors, by descending reliability."""
        return [e for r in self.frames if (e := r.scene_errors_m) is not None]

    @property
    def scene_error_by_range(self) -> list[RangeBand]:
        """Scene-coordinate errors by the voxels' range from the sensor, over every frame."""
        solved = [r for r in self.frames
                  if r.scene_errors_m is not None and r.scene_ranges_m is not None]
        return errors_by_range([r.scene_errors_m for r in solved],
                               [r.scene_ranges_m for r in solved])

    @property
    def median_timings_ms(self) -> dict[str, float]:
        """Median time of each stage over the solved frames (NaN: none)."""
        return {k: float(np.median(v)) if (v := [r.timings_ms[k] for r in self.frames
                                                  if k in r.timings_ms]) else float("nan")
                for k in TIMED_STAGES}

    def as_dict(self) -> dict:
        return {"overall": self.overall.as_dict(),
                "per_sequence": {k: v.as_dict() for k, v in self.per_sequence.items()},
                "median_selected_residual_m": self.median_selected_residual_m,
                "median_reliable_half_residual_m": self.median_reliable_half_residual_m,
                "median_best_half_residual_m": self.median_best_half_residual_m,
                "scene_error_by_range": [b.as_dict() for b in self.scene_error_by_range],
                "median_timings_ms": self.median_timings_ms}


def evaluate_frame(reloc: Relocalizer, spec: DatasetSpec, frame: Frame,
                   transform: ScanTransform | None = None) -> FrameResult:
    """Relocalize one frame; a solver failure gives infinite errors instead of an exception."""
    scan = spec.read_scan(frame.path)
    xyzi = np.column_stack([scan.points, scan.intensity]).astype(np.float64)
    if transform is not None:
        xyzi = transform(xyzi, frame)
    try:
        pred = reloc.predict(xyzi)
    except PoseError:
        nan = np.full((4, 4), np.nan)
        return FrameResult(frame.sequence, frame.timestamp, np.inf, np.inf, nan, np.nan,
                           xy_error_m=np.inf, yaw_error_deg=np.inf)
    t_err, r_err = pose_error(pred.pose, frame.pose_44)
    xy_err, yaw_err = planar_errors(pred.pose, frame.pose_44)
    residual_m = scene_residuals(pred, frame.pose_44)
    order = top_k_by_reliability(pred.reliability, len(residual_m))
    ranges_m = np.linalg.norm(np.asarray(pred.local_points)[order, :2], axis=1)
    stages = {k: float(pred.timings_ms.get(k, np.nan)) for k in TIMED_STAGES}
    return FrameResult(frame.sequence, frame.timestamp, t_err, r_err, pred.pose,
                       pred.timings_ms["total"], float(np.median(residual_m[pred.selected])),
                       xy_err, yaw_err, stages, residual_m[order].astype(np.float32),
                       ranges_m.astype(np.float32))


def evaluate(reloc: Relocalizer, spec: DatasetSpec, frames: Sequence[Frame],
             out_dir: str | Path | None = None, transform: ScanTransform | None = None,
             progress: bool = True) -> EvalReport:
    """Evaluate ``frames``; with ``out_dir``, write errors.csv, summary.json and plots."""
    results = [evaluate_frame(reloc, spec, f, transform)
               for f in tqdm(frames, desc="evaluate", unit="scan", disable=not progress)]
    report = _report(results)
    if out_dir is not None:
        write_report(report, {(f.sequence, f.timestamp): f for f in frames}, Path(out_dir))
    return report


def _report(results: list[FrameResult]) -> EvalReport:
    def metrics(rs):
        return compute_metrics([r.translation_error_m for r in rs],
                               [r.rotation_error_deg for r in rs],
                               [r.xy_error_m for r in rs], [r.yaw_error_deg for r in rs])

    sequences = sorted({r.sequence for r in results})
    per_seq = {s: metrics([r for r in results if r.sequence == s]) for s in sequences}
    return EvalReport(results, metrics(results), per_seq)


def write_report(report: EvalReport, frames: dict[tuple[str, int], Frame], out: Path) -> None:
    """errors.csv (per frame), summary.json and one trajectory plot per sequence."""
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["sequence", "timestamp", "translation_error_m", "rotation_error_deg",
                "x", "y", "z", "time_ms", "selected_residual_m", "qw", "qx", "qy", "qz",
                "xy_error_m", "yaw_error_deg", *(f"{k}_ms" for k in TIMED_STAGES)])
    for r in report.frames:
        w.writerow([r.sequence, r.timestamp, f"{r.translation_error_m:.6f}",
                    f"{r.rotation_error_deg:.6f}", *(f"{v:.6f}" for v in r.pose[:3, 3]),
                    f"{r.time_ms:.2f}", f"{r.selected_residual_m:.4f}",
                    *(f"{v:.9f}" for v in r.quaternion_wxyz), f"{r.xy_error_m:.6f}",
                    f"{r.yaw_error_deg:.6f}",
                    *(f"{r.timings_ms.get(k, np.nan):.2f}" for k in TIMED_STAGES)])
    atomic_write_text(out / "errors.csv", buf.getvalue())
    atomic_write_text(out / "summary.json", json.dumps(report.as_dict(), indent=2))
    for seq in report.per_sequence:
        rs = [r for r in report.frames if r.sequence == seq]
        gt = np.array([frames[(r.sequence, r.timestamp)].pose_44[:3, 3] for r in rs])
        pred = np.array([r.pose[:3, 3] for r in rs])
        m = report.per_sequence[seq]
        plot_trajectory(gt[:, :2], pred[:, :2], out / f"trajectory_{seq}.png",
                        f"{seq}: {m.mean_translation_m:.2f} m, {m.mean_rotation_deg:.2f} deg")
    write_figures(report, out)


def write_figures(report: EvalReport, out: Path) -> None:
    """Position-error CDF, scene-point error by reliability percentile, error histogram and
    scene-point error by range."""
    errors = {seq: [r.translation_error_m for r in report.frames if r.sequence == seq]
              for seq in report.per_sequence}
    plot_error_cdf(errors, out / "position_error_cdf.png",
                   f"CDF of position error over {len(report.frames)} frames")
    scene = report.scene_errors()
    plot_error_by_reliability(scene, out / "scene_error_by_reliability.png",
                              "Mean scene-point error by reliability percentile")
    pooled = np.concatenate(scene) if scene else np.zeros(0)
    plot_error_histogram(pooled, out / "scene_error_histogram.png",
                         f"Scene-point errors of {len(pooled)} voxels in {len(scene)} frames")
    plot_error_by_range(report.scene_error_by_range, out / "scene_error_by_range.png",
                        "Median scene-point error by range from the sensor")
