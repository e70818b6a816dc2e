"""A small sparse convolution engine in plain PyTorch (CPU and CUDA, float32 and float64).

Coordinates are integer voxel indices ``[batch, azimuth, radial, height]`` in input (stride-1)
units. Every operator can be cyclic along the azimuth axis with the period of the coordinate
space (paper eq. cyclic_padding, implemented as a modular neighbour lookup).
"""

from leader.sparse.kernel_map import KernelMap, kernel_offsets
from leader.sparse.nn import (
    SparseBatchNorm,
    SparseConv,
    SparseConvTranspose,
    SparseLeakyReLU,
    SparseLinear,
    SparseMaxPool,
)
from leader.sparse.ops import sparse_conv, sparse_conv_transpose, sparse_max_pool
from leader.sparse.tensor import BatchedSpace, CoordinateSpace, SparseTensor, cat_features

__all__ = [
    "BatchedSpace",
    "CoordinateSpace",
    "KernelMap",
    "SparseBatchNorm",
    "SparseConv",
    "SparseConvTranspose",
    "SparseLeakyReLU",
    "SparseLinear",
    "SparseMaxPool",
    "SparseTensor",
    "cat_features",
    "kernel_offsets",
    "sparse_conv",
    "sparse_conv_transpose",
    "sparse_max_pool",
]
