"""Building blocks of the encoder: per-voxel FC blocks and cyclic sparse residual blocks."""

from __future__ import annotations

from torch import nn

from leader.sparse import (
    SparseBatchNorm,
    SparseConv,
    SparseLeakyReLU,
    SparseLinear,
    SparseTensor,
)


class FCBlock(nn.Module):
    """Per-voxel Linear -> BatchNorm -> LeakyReLU plus a linear residual (the encoder stem)."""

    def __init__(self, in_channels: int, out_channels: int, slope: float) -> None:
        super().__init__()
        self.main = nn.Sequential(nn.Linear(in_channels, out_channels),
                                  nn.BatchNorm1d(out_channels), nn.LeakyReLU(slope))
        self.skip = nn.Linear(in_channels, out_channels, bias=False)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.with_feats(self.main(x.feats) + self.skip(x.feats))


class ConvBNAct(nn.Sequential):
    """Cyclic sparse convolution -> BatchNorm -> LeakyReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel: int, stride: int = 1,
                 dilation: int = 1, slope: float = 0.01, cyclic: bool = True) -> None:
        super().__init__(
            SparseConv(in_channels, out_channels, kernel, stride, dilation, cyclic=cyclic),
            SparseBatchNorm(out_channels), SparseLeakyReLU(slope))


class ResidualBlock(nn.Module):
    """Two cyclic k3 submanifold convolutions with a residual connection.

    A per-voxel linear projection aligns the skip path when the channel count changes.
    ``dropout`` (training only) drops features between the two convolutions.
    """

    def __init__(self, in_channels: int, out_channels: int, dilation: int = 1,
                 slope: float = 0.01, cyclic: bool = True, dropout: float = 0.0) -> None:
        super().__init__()
        self.conv1 = ConvBNAct(in_channels, out_channels, 3, 1, dilation, slope, cyclic)
        self.drop = nn.Dropout(dropout) if dropout else None
        self.conv2 = SparseConv(out_channels, out_channels, 3, 1, dilation, cyclic=cyclic)
        self.norm2 = SparseBatchNorm(out_channels)
        self.skip = (None if in_channels == out_channels else
                     nn.Sequential(SparseLinear(in_channels, out_channels, bias=False),
                                   SparseBatchNorm(out_channels)))
        self.act = SparseLeakyReLU(slope)

    def forward(self, x: SparseTensor) -> SparseTensor:
        y = self.conv1(x)
        if self.drop is not None:
            y = y.with_feats(self.drop(y.feats))
        y = self.norm2(self.conv2(y))
        skip = x if self.skip is None else self.skip(x)
        return self.act(y.with_feats(y.feats + skip.feats))
