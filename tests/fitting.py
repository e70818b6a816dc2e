"""Overfit a tiny LeaderNet to a few scans with known poses (for inference tests)."""

from __future__ import annotations

import numpy as np
import torch

from leader.loss import trr_loss
from leader.model import LeaderNet, make_config
from leader.preprocess import PreprocessConfig, preprocess_scan, scene_coordinate_targets
from leader.relocalizer import recover_local_points, regress
from leader.train.schedule import make_schedule


def scan_targets(model: LeaderNet, scan, T_gt_44, center_3):
    """Scene-coordinate targets of the encoder-output voxels of one preprocessed scan."""
    out = regress(model, scan)
    local = recover_local_points(out.coords_m4[:, 1:].numpy(), out.stride,
                                 model.config.projection)
    return scene_coordinate_targets(local, T_gt_44, scan.T_plane_44, center_3)


def overfit_tiny(scans_xyzi, poses_44, preprocess: PreprocessConfig, steps: int = 150,
                 seed: int = 0, lr: float = 3e-3):
    """Train a tiny net with TRR (warm-up + cosine) on the given scans; returns (model, center,
    losses)."""
    torch.manual_seed(seed)
    model = LeaderNet(make_config("tiny", coordinate_scale=10.0,
                                  projection=preprocess.projection))
    center = np.mean([T[:3, 3] for T in poses_44], axis=0)
    pre = [preprocess_scan(s, preprocess) for s in scans_xyzi]
    targets = [torch.from_numpy(scan_targets(model, p, T, center)).float()
               for p, T in zip(pre, poses_44, strict=True)]
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = make_schedule("cosine", opt, gamma=1.0, total_steps=steps,
                          warmup_steps=steps // 10, final_ratio=0.0).scheduler
    losses = []
    model.train()
    for _ in range(steps):
        x = model.make_input([torch.from_numpy(p.coords_m3) for p in pre],
                             [torch.from_numpy(p.features_m3) for p in pre])
        out = model(x)
        gt = torch.cat(targets)  # rows follow batch order, as the output rows do
        loss = trr_loss(out.xyz_m3, gt, out.u_m, out.batch_index).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
    return model.eval(), center, losses
