"""``torch.nn`` modules over :class:`SparseTensor`: convolutions, pooling, norms, pointwise."""

from __future__ import annotations

import math

import torch
from torch import nn

from leader.sparse.ops import sparse_conv, sparse_conv_transpose, sparse_max_pool
from leader.sparse.tensor import SparseTensor


class _KernelModule(nn.Module):
    """Shared weight handling of the convolution modules: weight (K, C_in, C_out)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int,
                 dilation: int, bias: bool, cyclic: bool) -> None:
        super().__init__()
        self.in_channels, self.out_channels = in_channels, out_channels
        self.kernel_size, self.stride, self.dilation, self.cyclic = (
            kernel_size, stride, dilation, cyclic)
        volume = kernel_size**3
        self.weight = nn.Parameter(torch.empty(volume, in_channels, out_channels))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        fan_in = self.weight.shape[0] * self.in_channels
        bound = 1.0 / math.sqrt(fan_in)
        nn.init.uniform_(self.weight, -bound, bound)
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def _add_bias(self, y: SparseTensor) -> SparseTensor:
        return y if self.bias is None else y.with_feats(y.feats + self.bias)

    def extra_repr(self) -> str:
        return (f"{self.in_channels}, {self.out_channels}, kernel={self.kernel_size}, "
                f"stride={self.stride}, dilation={self.dilation}, cyclic={self.cyclic}")


class SparseConv(_KernelModule):
    """Sparse convolution (submanifold at stride 1); cyclic along azimuth by default."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3,
                 stride: int = 1, dilation: int = 1, bias: bool = False,
                 cyclic: bool = True) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride, dilation, bias, cyclic)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return self._add_bias(sparse_conv(x, self.weight, self.kernel_size, self.stride,
                                          self.dilation, self.cyclic))


class SparseConvTranspose(_KernelModule):
    """Transposed sparse convolution into the finer level ``x.stride // stride``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 2,
                 stride: int = 2, dilation: int = 1, bias: bool = False,
                 cyclic: bool = True) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride, dilation, bias, cyclic)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return self._add_bias(sparse_conv_transpose(x, self.weight, self.kernel_size,
                                                    self.stride, self.dilation, self.cyclic))


class SparseMaxPool(nn.Module):
    """Max-pooling over occupied voxels; cyclic along azimuth by default."""

    def __init__(self, kernel_size: int = 2, stride: int = 2, dilation: int = 1,
                 cyclic: bool = True) -> None:
        super().__init__()
        self.kernel_size, self.stride, self.dilation, self.cyclic = (
            kernel_size, stride, dilation, cyclic)

    def forward(self, x: SparseTensor) -> SparseTensor:
        return sparse_max_pool(x, self.kernel_size, self.stride, self.dilation, self.cyclic)


class _Pointwise(nn.Module):
    """Apply a dense per-row module to the features, keeping coordinates."""

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.module = module

    def forward(self, x: SparseTensor) -> SparseTensor:
        return x.with_feats(self.module(x.feats))


class SparseBatchNorm(_Pointwise):
    def __init__(self, channels: int, momentum: float = 0.1) -> None:
        super().__init__(nn.BatchNorm1d(channels, momentum=momentum))


class SparseLinear(_Pointwise):
    def __init__(self, in_channels: int, out_channels: int, bias: bool = True) -> None:
        super().__init__(nn.Linear(in_channels, out_channels, bias=bias))


class SparseLeakyReLU(_Pointwise):
    def __init__(self, negative_slope: float = 0.01) -> None:
        super().__init__(nn.LeakyReLU(negative_slope))
