"""The forward pass of one training batch and its per-scan loss (eq. trr_loss by default).

Shared by the training loop, the validation pass and the learning benchmarks, so the three
cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from leader.data.batch import ScanBatch
from leader.loss import get_loss
from leader.model import LeaderNet, NetworkOutput
from leader.train.precision import autocast, full


@dataclass
class BatchLoss:
    per_scan_b: torch.Tensor  # (B,) loss of each scan of the batch
    out: NetworkOutput
    targets_k3: torch.Tensor  # ground-truth scene coordinates, rows of ``out.xyz_m3``


def batch_loss(model: LeaderNet, batch: ScanBatch, loss: str, precision: str = "fp32",
               net: torch.nn.Module | None = None) -> BatchLoss:
    """Run ``net`` (the model, or its DDP wrapper) on ``batch`` and score it with ``loss``.

    The batch must carry its scans' coordinate spaces (:class:`ScanBatch` ``spaces``).
    """
    if batch.spaces is None:
        raise ValueError("batch_loss: the batch has no coordinate spaces")
    with autocast(model.device, precision):
        out = (net or model)(model.make_batch(batch.spaces, [batch.feats_n3]))
        gt_k3 = batch.targets_k3.to(out.xyz_m3)
        if out.xyz_m3.shape[0] != gt_k3.shape[0]:
            raise RuntimeError("encoder output voxels do not match the prepared targets")
        per_scan = get_loss(loss).fn(full(out.xyz_m3), full(gt_k3), full(out.u_m),
                                     out.batch_index, len(batch))
    return BatchLoss(per_scan, out, gt_k3)
