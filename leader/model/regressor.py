"""Multihead Max Regressor, paper sec. 3.2 (eq. mhms).

Each of the ``layers`` blocks projects the N-dim feature to k*N, takes the maximum over the k
heads per dimension, adds the block input and normalises; a final head outputs the scene
coordinate (x, y, z) and the reliability score u per voxel.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class RegressorConfig:
    width: int = 512
    heads: int = 4
    layers: int = 5
    negative_slope: float = 0.01


class MultiHeadMaxLayer(nn.Module):
    """Eq. mhms: F' = max_k Reshape_{N x k}(W_d F + b_d), with the FFN-style pre-projection."""

    def __init__(self, width: int, heads: int, slope: float) -> None:
        super().__init__()
        self.heads = heads
        self.pre = nn.Sequential(nn.Linear(width, width), nn.LayerNorm(width),
                                 nn.LeakyReLU(slope))
        self.expand = nn.Linear(width, width * heads)
        self.expand_norm = nn.LayerNorm(width * heads)
        self.post = nn.Sequential(nn.LayerNorm(width), nn.LeakyReLU(slope))

    def forward(self, f_nc: torch.Tensor) -> torch.Tensor:
        h_nck = self.expand_norm(self.expand(self.pre(f_nc))).view(f_nc.shape[0], -1, self.heads)
        return self.post(f_nc + h_nck.amax(dim=2))


class MultiHeadMaxRegressor(nn.Module):
    """Per-voxel regression of (x, y, z, u) from encoder features."""

    def __init__(self, in_channels: int, cfg: RegressorConfig) -> None:
        super().__init__()
        slope = cfg.negative_slope
        self.inp = (nn.Identity() if in_channels == cfg.width else
                    nn.Linear(in_channels, cfg.width))
        self.layers = nn.Sequential(*[MultiHeadMaxLayer(cfg.width, cfg.heads, slope)
                                      for _ in range(cfg.layers)])
        self.head = nn.Sequential(nn.Linear(cfg.width, cfg.width), nn.LayerNorm(cfg.width),
                                  nn.LeakyReLU(slope), nn.Linear(cfg.width, 4))
        self.reset_parameters(slope)

    def reset_parameters(self, slope: float) -> None:
        """kaiming_uniform (a = slope) weights and zero biases, as the public code."""
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.kaiming_uniform_(m.weight, a=slope)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)

    def forward(self, f_nc: torch.Tensor) -> torch.Tensor:
        return self.head(self.layers(self.inp(f_nc)))
