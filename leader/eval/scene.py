"""Scene-coordinate errors of a network on prepared samples (what the training optimises).

Per scan: the median of ||c_hat - c_gt|| over all encoder-output voxels and over the reliable
half that the solver gets (eq. selection); then the median over scans. Eval mode, no grad.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from leader.data.learning import TrainingSample
from leader.loss import get_loss, raw_errors
from leader.model import LeaderNet
from leader.pose import select_reliable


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
