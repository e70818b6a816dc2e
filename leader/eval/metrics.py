"""Pose-error metrics of the paper (mean/median position and orientation error, coverage at
error thresholds, the 99 % threshold) as a typed object."""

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

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def compute_metrics(t_err_m: ArrayLike, r_err_deg: ArrayLike) -> PoseMetrics:
    """MPE/MOE (supplementary "Evaluation Metrics"), medians, coverage; inf marks failures."""
    t = np.asarray(t_err_m, dtype=np.float64)
    r = np.asarray(r_err_deg, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(r)
    n = len(t)

    def _stat(fn, x):
        return float(fn(x[ok])) if ok.any() else float("nan")

    within = {f"{th:g}": float(np.mean(t < th)) if n else float("nan")
              for th in COVERAGE_THRESHOLDS_M}
    # An observed error (no interpolation), so failures (inf) propagate instead of giving NaN.
    p99 = float(np.quantile(np.where(ok, t, np.inf), 0.99, method="higher")) if n else np.nan
    return PoseMetrics(n, int((~ok).sum()), _stat(np.mean, t), _stat(np.median, t),
                       _stat(np.mean, r), _stat(np.median, r), within, p99)
