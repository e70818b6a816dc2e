"""The validation pass after every epoch: loss and scene-coordinate error on held-out scans.

Each process evaluates every ``world``-th scan (eval mode, running BatchNorm statistics) and
the sums are added over all processes, so the metrics cover the whole validation set.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from leader.data.batch import batch_samples
from leader.data.learning import TrainingSample
from leader.data.stream import CachedSamples, load_all
from leader.loss import raw_errors
from leader.model import LeaderNet
from leader.train.distributed import DistContext
from leader.train.step import batch_loss


@torch.no_grad()
def validate(model: LeaderNet, samples: CachedSamples | Sequence[TrainingSample],
             batch_size: int, loss_name: str, ctx: DistContext, precision: str = "fp32"
             ) -> dict[str, float]:
    """val_loss (mean per scan), val_error_m (mean per voxel), val_within_1m, val_scans."""
    was_training = model.training
    model.eval()
    mine = list(range(ctx.rank, len(samples), ctx.world))
    sums = [0.0] * 5  # loss, scans, error, voxels, voxels within 1 m
    for lo in range(0, len(mine), batch_size):
        batch = load_all(samples, mine[lo:lo + batch_size])
        spaces = [model.scan_space(torch.from_numpy(s.coords_m3)) for s in batch]
        scored = batch_loss(model, batch_samples(batch, spaces), loss_name, precision)
        out, gt_k3, per_scan = scored.out, scored.targets_k3, scored.per_scan_b
        err_k = raw_errors(out.xyz_m3.float(), gt_k3.float())
        for k, v in enumerate((per_scan.sum(), len(batch), err_k.sum(), err_k.numel(),
                               (err_k < 1.0).sum())):
            sums[k] += float(v)
    model.train(was_training)
    loss, scans, err, voxels, within = ctx.sum(sums)
    return {"val_loss": loss / max(scans, 1), "val_error_m": err / max(voxels, 1),
            "val_within_1m": within / max(voxels, 1), "val_scans": scans}

