"""Pose-error metrics of the paper (mean/median position and orientation error, coverage at
error thresholds, the 99 % thresholds; the supplementary's xy-plane position and yaw-only
orientation errors) as a typed object."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

COVERAGE_THRESHOLDS_M = (0.5, 1.0, 5.0)


@dataclass(frozen=True)
class PoseMetrics:
    """Errors over frames; failed frames (no pose) count as errors of +inf."""

    frames: int
    failures: int
    mean_translation_m: float
    median_translation_m: float
    mean_rotation_deg: float
    median_rotation_deg: float
    within_m: dict[str, float]  # fraction of frames under each threshold
    p99_translation_m: float
    p99_rotation_deg: float = float("nan")
    # Supplementary "comparison with retrieval methods": position error in the xy plane and
    # orientation error as the yaw difference (what planar baselines report).
    mean_xy_m: float = float("nan")
    median_xy_m: float = float("nan")
    mean_yaw_deg: float = float("nan")
    median_yaw_deg: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def planar_errors(T_est_44: ArrayLike, T_gt_44: ArrayLike) -> tuple[float, float]:
    """(xy-plane position error in m, |yaw difference| in degrees, wrapped to [0, 180])."""
    A, B = np.asarray(T_est_44, dtype=np.float64), np.asarray(T_gt_44, dtype=np.float64)
    xy = float(np.hypot(*(A[:2, 3] - B[:2, 3])))
    dyaw = np.arctan2(A[1, 0], A[0, 0]) - np.arctan2(B[1, 0], B[0, 0])
    return xy, float(np.degrees(np.abs(np.arctan2(np.sin(dyaw), np.cos(dyaw)))))


def compute_metrics(t_err_m: ArrayLike, r_err_deg: ArrayLike, xy_err_m: ArrayLike | None = None,
                    yaw_err_deg: ArrayLike | None = None) -> PoseMetrics:
    """MPE/MOE (supplementary "Evaluation Metrics"), medians, coverage, p99s; with the planar
    errors also their means and medians. inf marks failures."""
    t = np.asarray(t_err_m, dtype=np.float64)
    r = np.asarray(r_err_deg, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(r)
    n = len(t)

    def _stat(fn, x):
        return float(fn(np.asarray(x, dtype=np.float64)[ok])) if ok.any() else float("nan")

    def _p99(x):  # an observed error (no interpolation): failures (inf) propagate, not NaN
        return float(np.quantile(np.where(ok, x, np.inf), 0.99, method="higher")) if n else np.nan

    within = {f"{th:g}": float(np.mean(t < th)) if n else float("nan")
              for th in COVERAGE_THRESHOLDS_M}
    planar = ((_stat(np.mean, xy_err_m), _stat(np.median, xy_err_m)) if xy_err_m is not None
              else (np.nan, np.nan))
    planar += ((_stat(np.mean, yaw_err_deg), _stat(np.median, yaw_err_deg))
               if yaw_err_deg is not None else (np.nan, np.nan))
    return PoseMetrics(n, int((~ok).sum()), _stat(np.mean, t), _stat(np.median, t),
                       _stat(np.mean, r), _stat(np.median, r), within, _p99(t), _p99(r),
                       *planar)
