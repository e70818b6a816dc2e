"""Training losses, each returning one loss per scan of the batch.

``trr_loss`` is the paper's Truncated Relative Reliability loss (eqs. rawloss, scale, trunc,
point_weight, finaloss); ``mean_euclidean_loss`` and ``matching_loss`` are the supplementary's
ablation baselines. A registry maps names to losses and says how the fourth network output
turns into a reliability score for selection (eq. selection).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch

from leader.errors import ConfigError
from leader.pose.select import RELIABLE_RATIO

K_SCALE = math.log(10.0) / math.pi  # K_s: bounds the max/min weight ratio at 10
U_CLAMP = 10.0 * math.pi  # truncation range of eq. trunc
DENOMINATOR_EPS = 1e-6  # lower clamp of the per-scan weight denominator (public code)


def raw_errors(pred_xyz_n3: torch.Tensor, gt_xyz_n3: torch.Tensor) -> torch.Tensor:
    """Eq. rawloss: L_raw,i = ||c_gt,i - c_hat,i||_2."""
    return torch.linalg.vector_norm(pred_xyz_n3 - gt_xyz_n3.to(pred_xyz_n3.dtype), dim=1)


def scaled_reliability(u_n: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Eqs. scale and trunc: (arctan(u) K_s, arctan(clamp(u, -10 pi, 10 pi)) K_s)."""
    u_scale = torch.atan(u_n) * K_SCALE
    u_cut = torch.atan(u_n.clamp(-U_CLAMP, U_CLAMP)) * K_SCALE
    return u_scale, u_cut


def _num_scans(batch_index_n: torch.Tensor, num_scans: int | None) -> int:
    if num_scans is not None:
        return num_scans
    return int(batch_index_n.max().item()) + 1 if batch_index_n.numel() else 0


def _per_scan_sum(values_n: torch.Tensor, batch_index_n: torch.Tensor, num_scans: int
                  ) -> torch.Tensor:
    return values_n.new_zeros(num_scans).index_add(0, batch_index_n, values_n)


def trr_weights(u_n: torch.Tensor, batch_index_n: torch.Tensor, num_scans: int | None = None
                ) -> torch.Tensor:
    """Eq. point_weight: w_i = exp(max(u_scale, u_cut)_i) / sum_j exp(min(u_scale, u_cut)_j).

    The denominator runs over the points of the same scan, so scans never interact. Inside
    [-10 pi, 10 pi] both scores agree and w is a per-scan softmax of the scaled scores.
    """
    u_scale, u_cut = scaled_reliability(u_n)
    numer_n = torch.exp(torch.maximum(u_scale, u_cut))
    denom_b = _per_scan_sum(torch.exp(torch.minimum(u_scale, u_cut)), batch_index_n,
                            _num_scans(batch_index_n, num_scans))
    return numer_n / denom_b.clamp_min(DENOMINATOR_EPS)[batch_index_n]


def trr_loss(pred_xyz: torch.Tensor, gt_xyz: torch.Tensor, u: torch.Tensor,
             batch_index: torch.Tensor, num_scans: int | None = None) -> torch.Tensor:
    """Eq. finaloss per scan: L_TRR,b = sum_{i in b} w_i L_raw,i. Returns a (B,) tensor."""
    _check(pred_xyz, gt_xyz, u, batch_index)
    w_n = trr_weights(u, batch_index, num_scans)
    return _per_scan_sum(w_n * raw_errors(pred_xyz, gt_xyz), batch_index,
                         _num_scans(batch_index, num_scans))


def mean_euclidean_loss(pred_xyz: torch.Tensor, gt_xyz: torch.Tensor, u: torch.Tensor,
                        batch_index: torch.Tensor, num_scans: int | None = None
                        ) -> torch.Tensor:
    """Supplementary baseline: per-scan mean of L_raw,i (u is unused)."""
    _check(pred_xyz, gt_xyz, u, batch_index)
    b = _num_scans(batch_index, num_scans)
    total = _per_scan_sum(raw_errors(pred_xyz, gt_xyz), batch_index, b)
    count = _per_scan_sum(torch.ones_like(u), batch_index, b)
    return total / count.clamp_min(1.0)


def matching_loss(pred_xyz: torch.Tensor, gt_xyz: torch.Tensor, u: torch.Tensor,
                  batch_index: torch.Tensor, num_scans: int | None = None,
                  sigma_max: float = 1.0) -> torch.Tensor:
    """Supplementary's modified RSKDD-Net matching loss with sigma_i = u_i (raw output).

    w_i = max(sigma_max - sigma_i, 0.01), normalised per scan; loss = sum_i w~_i L_raw,i.
    A small sigma means a reliable point, so its reliability score is -u.
    """
    _check(pred_xyz, gt_xyz, u, batch_index)
    b = _num_scans(batch_index, num_scans)
    w_n = torch.clamp(sigma_max - u, min=0.01)
    w_n = w_n / _per_scan_sum(w_n, batch_index, b)[batch_index]
    return _per_scan_sum(w_n * raw_errors(pred_xyz, gt_xyz), batch_index, b)


def _check(pred: torch.Tensor, gt: torch.Tensor, u: torch.Tensor, batch: torch.Tensor) -> None:
    n = pred.shape[0]
    if pred.shape != (n, 3) or gt.shape != (n, 3) or u.shape != (n,) or batch.shape != (n,):
        raise ConfigError(f"loss inputs: expected pred (N,3), gt (N,3), u (N,), batch (N,); got "
                          f"{tuple(pred.shape)}, {tuple(gt.shape)}, {tuple(u.shape)}, "
                          f"{tuple(batch.shape)}")
    if batch.dtype != torch.int64:
        raise ConfigError(f"loss inputs: batch_index must be int64, got {batch.dtype}")


LossFn = Callable[..., torch.Tensor]


@dataclass(frozen=True)
class LossSpec:
    """A loss and the map from the network's fourth output to a reliability score."""

    fn: LossFn
    reliability: Callable[[torch.Tensor], torch.Tensor]
    # False where the loss leaves the fourth output untrained: selecting by it would keep an
    # arbitrary half, so such a model is evaluated on every point (Table 3, method 4).
    trains_reliability: bool = True

    @property
    def test_select_ratio(self) -> float:
        """The fraction of points a model trained with this loss hands the solver."""
        return RELIABLE_RATIO if self.trains_reliability else 1.0


LOSSES: dict[str, LossSpec] = {
    "trr": LossSpec(trr_loss, lambda u: u),
    "mean": LossSpec(mean_euclidean_loss, lambda u: u, trains_reliability=False),
    "matching": LossSpec(matching_loss, lambda u: -u),
}


def get_loss(name: str) -> LossSpec:
    if name not in LOSSES:
        raise ConfigError(f"loss: expected one of {sorted(LOSSES)}, got {name!r}")
    return LOSSES[name]
