"""Scene-coordinate errors of a network on prepared samples (what the training optimises).

Per scan: the median of ||c_hat - c_gt|| over all encoder-output voxels and over the reliable
half that the solver gets (eq. selection); then the median over scans. Eval mode, no grad.
Also what a perfect ranking would select (each scan's lowest-error half) and the errors by the
voxels' range from the sensor, from per-frame errors sorted by reliability.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from leader.data.learning import TrainingSample
from leader.errors import GeometryError
from leader.loss import get_loss, raw_errors
from leader.model import LeaderNet
from leader.pose import select_reliable, selection_size

#: Lower edges of the range bands of :func:`errors_by_range`, m (the last band is open).
RANGE_EDGES_M = (0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 80.0)


@dataclass(frozen=True)
class SceneErrors:
    median_m: float  # median over scans of the per-scan median error, all voxels
    reliable_median_m: float  # the same over the selected (most reliable) voxels
    scans: int


def scene_errors(model: LeaderNet, samples: Sequence[TrainingSample], loss: str = "trr",
                 select_ratio: float = 0.5, min_points: int = 50) -> SceneErrors:
    """Median errors of ``model`` on ``samples`` (their targets), one scan at a time."""
    was_training = model.training
    model.eval()
    reliability = get_loss(loss).reliability
    errors, scores = [], []
    with torch.inference_mode():
        for s in samples:
            out = model(model.make_input([torch.from_numpy(s.coords_m3)],
                                         [torch.from_numpy(s.features_m3)]))
            gt = torch.from_numpy(s.targets_k3).to(out.xyz_m3)
            errors.append(raw_errors(out.xyz_m3, gt).float().cpu().numpy())
            scores.append(reliability(out.u_m).float().cpu().numpy())
    model.train(was_training)
    return median_errors(errors, scores, select_ratio, min_points)


def median_errors(errors: Sequence[np.ndarray], scores: Sequence[np.ndarray],
                  select_ratio: float = 0.5, min_points: int = 50) -> SceneErrors:
    """The medians of :class:`SceneErrors` from each scan's errors and reliability scores."""
    medians = [np.median(err) for err in errors]
    reliable = [np.median(err[select_reliable(u, select_ratio, min_points)])
                for err, u in zip(errors, scores, strict=True)]
    return SceneErrors(float(np.median(medians)), float(np.median(reliable)), len(medians))


def reliable_half_median(errors_by_reliability: Sequence[np.ndarray]) -> float:
    """Median over frames of the median of each frame's most reliable voxels, as many as eq.
    selection keeps at the paper's ratio (each frame's errors by descending reliability)."""
    return _median_of_halves(errors_by_reliability, by_error=False)


def best_half_median(errors_by_reliability: Sequence[np.ndarray]) -> float:
    """The same over each frame's lowest errors: the residual a perfect reliability ranking
    would give, so the gap to :func:`reliable_half_median` is what the ranking loses."""
    return _median_of_halves(errors_by_reliability, by_error=True)


def _median_of_halves(errors: Sequence[np.ndarray], by_error: bool) -> float:
    """Median over the non-empty frames of each one's first ``selection_size`` errors, sorted
    ascending first when ``by_error`` (NaN: no frame)."""
    vals = [float(np.median((np.sort(e) if by_error else e)[:selection_size(len(e))]))
            for e in errors if len(e)]
    return float(np.median(vals)) if vals else float("nan")


@dataclass(frozen=True)
class RangeBand:
    """Scene-coordinate errors of the output voxels whose horizontal range lies in [lo, hi)."""

    lo_m: float
    hi_m: float  # inf: the last band
    share: float  # of all voxels
    median_m: float  # NaN: no voxel
    reliable_share: float  # of the band's voxels, in their frame's reliable half
    reliable_median_m: float  # of those (NaN: none)

    @property
    def label(self) -> str:
        """``lo-hi`` in metres, or ``>= lo`` for the open last band."""
        return f"{self.lo_m:g}-{self.hi_m:g}" if np.isfinite(self.hi_m) else f">= {self.lo_m:g}"

    def as_dict(self) -> dict:
        return {"lo_m": self.lo_m, "hi_m": self.hi_m, "share": self.share,
                "median_m": self.median_m, "reliable_share": self.reliable_share,
                "reliable_median_m": self.reliable_median_m}


def errors_by_range(errors_by_reliability: Sequence[np.ndarray],
                    ranges_by_reliability: Sequence[np.ndarray],
                    edges_m: Sequence[float] = RANGE_EDGES_M) -> list[RangeBand]:
    """Errors pooled over frames by range band; each frame's arrays are sorted by descending
    reliability, so its first ``selection_size(n)`` voxels are its reliable half."""
    err, rng, top = [], [], []
    for e, r in zip(errors_by_reliability, ranges_by_reliability, strict=True):
        if len(e) != len(r):
            raise GeometryError(f"errors_by_range: {len(e)} errors but {len(r)} ranges in a frame")
        err.append(np.asarray(e, np.float64))
        rng.append(np.asarray(r, np.float64))
        top.append(np.arange(len(e)) < selection_size(len(e)))
    err_n, rng_n, top_n = (np.concatenate(a) if a else np.zeros(0) for a in (err, rng, top))
    top_n = top_n.astype(bool)
    bounds = [*edges_m, np.inf]
    return [_band(lo, hi, err_n, top_n, (rng_n >= lo) & (rng_n < hi))
            for lo, hi in itertools.pairwise(bounds)]


def _band(lo: float, hi: float, err_n: np.ndarray, top_n: np.ndarray, in_n: np.ndarray
          ) -> RangeBand:
    def median(mask: np.ndarray) -> float:
        return float(np.median(err_n[mask])) if mask.any() else float("nan")

    count = int(in_n.sum())
    return RangeBand(float(lo), float(hi), count / len(err_n) if len(err_n) else 0.0,
                     median(in_n), float(top_n[in_n].mean()) if count else 0.0,
                     median(in_n & top_n))
