"""BatchNorm whose batch statistics cover the scans of every process (multi-process training).

The encoder normalises over all voxels of a batch, so one process with B scans and two with
B/2 each see different statistics unless the sums are shared: here each process adds its
per-channel sums and voxel count to the others' (a differentiable all-reduce, so the backward
pass shares the gradient sums too). The result equals one process normalising the whole batch,
up to the order of float additions. ``torch.nn.SyncBatchNorm`` does the same but refuses CPU
tensors, and gloo (CPU) runs must match single-process training too.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import nn

from leader.train.precision import full


class _AllReduceSum(torch.autograd.Function):
    """Sum over the group; the gradient of every copy is summed back (each process's loss
    depends on every process's input through the shared statistics)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, group: object) -> torch.Tensor:
        ctx.group = group
        y = x.clone()
        dist.all_reduce(y, group=group)
        return y

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        g = grad.clone()
        dist.all_reduce(g, group=ctx.group)
        return g, None


def all_reduce(x: torch.Tensor, group: object = None) -> torch.Tensor:
    return _AllReduceSum.apply(x, group)


class GlobalBatchNorm1d(nn.BatchNorm1d):
    """``nn.BatchNorm1d`` over (N, C) rows, statistics summed over ``group`` in training."""

    group: object = None

    def forward(self, x_nc: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_available() and dist.is_initialized()):
            return super().forward(x_nc)
        x_nc = full(x_nc)
        count = all_reduce(torch.tensor([float(x_nc.shape[0])], device=x_nc.device),
                           group=self.group)
        mean_c = all_reduce(x_nc.sum(dim=0), group=self.group) / count
        centred_nc = x_nc - mean_c
        var_c = all_reduce(centred_nc.square().sum(dim=0), group=self.group) / count
        self._track(mean_c.detach(), var_c.detach(), count.item())
        y_nc = centred_nc * torch.rsqrt(var_c + self.eps)
        return y_nc * self.weight + self.bias if self.affine else y_nc

    @torch.no_grad()
    def _track(self, mean_c: torch.Tensor, var_c: torch.Tensor, count: float) -> None:
        """Running statistics as ``nn.BatchNorm1d`` keeps them (unbiased variance)."""
        if not self.track_running_stats:
            return
        self.num_batches_tracked.add_(1)
        m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
        self.running_mean.mul_(1 - m).add_(mean_c, alpha=m)
        self.running_var.mul_(1 - m).add_(var_c * (count / max(count - 1.0, 1.0)), alpha=m)


def use_global_batchnorm(model: nn.Module, group: object = None) -> int:
    """Make every ``BatchNorm1d`` of ``model`` a :class:`GlobalBatchNorm1d` in place.

    Parameters, buffers and state-dict keys stay as they are. Returns how many were changed.
    """
    changed = 0
    for module in model.modules():
        if type(module) is nn.BatchNorm1d:
            module.__class__ = GlobalBatchNorm1d
            module.group = group
            changed += 1
    return changed
