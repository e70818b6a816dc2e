"""Robust Projection-based Geometric Encoder (RPGE), paper sec. 3.1 and supplementary
"Detailed Encoder Architecture".

Stem 3 -> 16 -> 32 (residual FC blocks); stages 1-4 halve the resolution (a cyclic k2 s2 conv
concatenated with a cyclic k2 s2 max-pool, then residual k3 blocks); stage 5 keeps stride 16 and
dilates by 2; stage 6 is a k2 stride-1 transposed conv, concatenated with the stage-4 output,
projected to 512 channels and refined by k3 dilation-2 blocks. Every convolution and pooling is
cyclic along azimuth, so the encoder commutes exactly with azimuth shifts by multiples of 16.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch
from torch import nn

from leader.errors import ConfigError
from leader.model.blocks import ConvBNAct, FCBlock, ResidualBlock
from leader.sparse import (
    SparseBatchNorm,
    SparseConvTranspose,
    SparseLeakyReLU,
    SparseLinear,
    SparseMaxPool,
    SparseTensor,
    cat_features,
)


@dataclass(frozen=True)
class EncoderConfig:
    """Sizes of the RPGE encoder; the defaults are the paper's."""

    in_channels: int = 3
    stem_channels: tuple[int, ...] = (16, 32)
    stage_channels: tuple[int, ...] = (32, 64, 128, 256, 384)
    out_channels: int = 512
    blocks_per_stage: int = 2
    stage5_dilation: int = 2
    fusion_dilation: int = 2
    negative_slope: float = 0.01
    cyclic: bool = True
    # Fixed scaling of the input features (r_xy, z, intensity) for conditioning.
    input_scale: tuple[float, ...] = (0.02, 0.1, 1.0)
    # Dropout between the two convolutions of every residual block, in training only (wide
    # residual networks' place for it); 0, the paper's, leaves the network as it was.
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"encoder.dropout: expected in [0, 1), got {self.dropout}")

    @property
    def total_stride(self) -> int:
        return 2 ** (len(self.stage_channels) - 1)


class DownStage(nn.Module):
    """Cyclic k2 conv concatenated with a cyclic k2 max-pool of the same window, then blocks."""

    def __init__(self, cin: int, cout: int, stride: int, dilation: int, cfg: EncoderConfig
                 ) -> None:
        super().__init__()
        slope, cyc = cfg.negative_slope, cfg.cyclic
        self.conv = ConvBNAct(cin, cout, 2, stride, dilation, slope, cyc)
        self.pool = SparseMaxPool(2, stride, dilation, cyc)
        widths = [cin + cout] + [cout] * cfg.blocks_per_stage
        self.blocks = nn.Sequential(*[ResidualBlock(a, cout, dilation, slope, cyc, cfg.dropout)
                                      for a in widths[:-1]])

    def forward(self, x: SparseTensor) -> SparseTensor:
        return self.blocks(cat_features(self.conv(x), self.pool(x)))


class FusionStage(nn.Module):
    """Stage 6: k2 stride-1 transposed conv, concat with the stage-4 output, FC, blocks."""

    def __init__(self, cin: int, skip: int, cfg: EncoderConfig) -> None:
        super().__init__()
        out, slope, cyc = cfg.out_channels, cfg.negative_slope, cfg.cyclic
        self.up = nn.Sequential(SparseConvTranspose(cin, out, 2, 1, cyclic=cyc),
                                SparseBatchNorm(out), SparseLeakyReLU(slope))
        self.fuse = nn.Sequential(SparseLinear(out + skip, out, bias=False),
                                  SparseBatchNorm(out), SparseLeakyReLU(slope))
        self.blocks = nn.Sequential(*[ResidualBlock(out, out, cfg.fusion_dilation, slope, cyc,
                                                    cfg.dropout)
                                      for _ in range(cfg.blocks_per_stage)])

    def forward(self, x: SparseTensor, skip: SparseTensor) -> SparseTensor:
        return self.blocks(self.fuse(cat_features(self.up(x), skip)))


class RPGEncoder(nn.Module):
    """The encoder: stride-1 voxel features (r, z, I) -> stride-16 features of ``out_channels``."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("input_scale", torch.tensor(cfg.input_scale, dtype=torch.float32))
        widths = [cfg.in_channels, *cfg.stem_channels]
        self.stem = nn.Sequential(*[FCBlock(a, b, cfg.negative_slope)
                                    for a, b in itertools.pairwise(widths)])
        chans = [cfg.stem_channels[-1], *cfg.stage_channels]
        n_down = len(cfg.stage_channels) - 1
        self.down = nn.ModuleList([DownStage(chans[i], chans[i + 1], 2, 1, cfg)
                                   for i in range(n_down)])
        self.context = DownStage(chans[-2], chans[-1], 1, cfg.stage5_dilation, cfg)
        self.fusion = FusionStage(chans[-1], chans[-2], cfg)

    def forward(self, x: SparseTensor) -> SparseTensor:
        # Stem on the scaled yaw-invariant features, then four stride-2 stages.
        y = self.stem(x.with_feats(x.feats * self.input_scale.to(x.feats.dtype)))
        for stage in self.down:
            y = stage(y)
        # Stage 5 enlarges the receptive field at stride 16; stage 6 fuses it with stage 4.
        return self.fusion(self.context(y), y)
