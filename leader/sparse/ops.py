"""Sparse convolution, transposed convolution and max-pooling as autograd functions.

Each op walks its kernel map offset by offset: gather the inputs of offset k, multiply by the
weight of offset k, add into the outputs (gather-matmul-index_add). The backward pass recomputes
the gathers instead of storing them, so memory stays at the size of the features.
Per output row the sum runs over offsets in a fixed order, so results do not depend on the order
of the voxels (which an azimuth shift permutes).
"""

from __future__ import annotations

import torch

from leader.errors import SparseError
from leader.sparse.kernel_map import KernelMap
from leader.sparse.tensor import SparseTensor


class _KernelMapConv(torch.autograd.Function):
    """out[o] = sum_k sum_{(i, o) in map_k} feats[i] @ weight[k]."""

    @staticmethod
    def forward(ctx, feats_nc: torch.Tensor, weight_kcd: torch.Tensor, kmap: KernelMap
                ) -> torch.Tensor:
        out_md = feats_nc.new_zeros(kmap.n_out, weight_kcd.shape[2])
        for k in range(kmap.volume):
            i, o = kmap.pairs(k)
            if kmap.identity[k]:
                out_md += feats_nc @ weight_kcd[k]
            elif i.numel():
                out_md.index_add_(0, o, feats_nc.index_select(0, i) @ weight_kcd[k])
        ctx.save_for_backward(feats_nc, weight_kcd)
        ctx.kmap = kmap
        return out_md

    @staticmethod
    def backward(ctx, grad_md: torch.Tensor):
        feats_nc, weight_kcd = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        grad_md = grad_md.contiguous()
        grad_feats = torch.zeros_like(feats_nc) if ctx.needs_input_grad[0] else None
        grad_weight = torch.zeros_like(weight_kcd) if ctx.needs_input_grad[1] else None
        for k in range(kmap.volume):
            i, o = kmap.pairs(k)
            if not i.numel():
                continue
            g_kd = grad_md if kmap.identity[k] else grad_md.index_select(0, o)
            x_kc = feats_nc if kmap.identity[k] else feats_nc.index_select(0, i)
            if grad_weight is not None:
                grad_weight[k] = x_kc.t() @ g_kd
            if grad_feats is not None:
                if kmap.identity[k]:
                    grad_feats += g_kd @ weight_kcd[k].t()
                else:
                    grad_feats.index_add_(0, i, g_kd @ weight_kcd[k].t())
        return grad_feats, grad_weight, None


class _KernelMapMaxPool(torch.autograd.Function):
    """out[o, c] = max over (i, o) in the map of feats[i, c]; the gradient goes to the argmax."""

    @staticmethod
    def forward(ctx, feats_nc: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
        n_out, channels = kmap.n_out, feats_nc.shape[1]
        out_mc = feats_nc.new_full((n_out, channels), float("-inf"))
        arg_mc = torch.full((n_out, channels), -1, dtype=torch.int64, device=feats_nc.device)
        for k in range(kmap.volume):
            i, o = kmap.pairs(k)
            if not i.numel():
                continue
            cand = feats_nc.index_select(0, i)
            cur = out_mc.index_select(0, o)
            better = cand > cur  # strict: the first offset wins ties, independent of row order
            out_mc[o] = torch.where(better, cand, cur)
            arg_mc[o] = torch.where(better, i[:, None].expand(-1, channels), arg_mc[o])
        if bool((arg_mc < 0).any()):
            raise SparseError("max_pool: an output voxel has no input in its kernel window")
        ctx.save_for_backward(arg_mc)
        ctx.n_in = feats_nc.shape[0]
        return out_mc

    @staticmethod
    def backward(ctx, grad_mc: torch.Tensor):
        (arg_mc,) = ctx.saved_tensors
        channels = grad_mc.shape[1]
        flat = arg_mc * channels + torch.arange(channels, device=grad_mc.device)[None, :]
        grad_nc = grad_mc.new_zeros(ctx.n_in * channels)
        grad_nc.index_add_(0, flat.reshape(-1), grad_mc.reshape(-1))
        return grad_nc.view(ctx.n_in, channels), None


def _check_weight(x: SparseTensor, weight_kcd: torch.Tensor, volume: int) -> None:
    if weight_kcd.ndim != 3 or weight_kcd.shape[0] != volume or \
            weight_kcd.shape[1] != x.num_channels:
        raise SparseError(f"weight: expected ({volume}, {x.num_channels}, C_out), got "
                          f"{tuple(weight_kcd.shape)}")


def sparse_conv(x: SparseTensor, weight_kcd: torch.Tensor, kernel_size: int, stride: int = 1,
                dilation: int = 1, cyclic: bool = True) -> SparseTensor:
    """Sparse convolution; stride 1 is submanifold (outputs at the input voxels).

    With stride s the outputs are the input voxels coarsened to ``x.stride * s``. Along azimuth
    the neighbour lookup is modular when ``cyclic`` (paper eq. cyclic_padding).
    """
    s_out = x.stride * stride
    kmap = x.space.conv_map(x.stride, s_out, kernel_size, dilation, cyclic)
    _check_weight(x, weight_kcd, kmap.volume)
    return SparseTensor(_KernelMapConv.apply(x.feats, weight_kcd, kmap), x.space, s_out)


def sparse_conv_transpose(x: SparseTensor, weight_kcd: torch.Tensor, kernel_size: int,
                          stride: int = 1, dilation: int = 1, cyclic: bool = True
                          ) -> SparseTensor:
    """Transposed sparse convolution into stride ``x.stride // stride``.

    Input voxel c adds ``feats[c] @ weight[k]`` to output voxel c + o_k * dilation * s_out, like
    a dense ``conv_transpose3d``; the output voxels are those of the finer level of the space.
    """
    if x.stride % stride:
        raise SparseError(f"conv_transpose: stride {stride} does not divide {x.stride}")
    s_out = x.stride // stride
    kmap = x.space.transpose_map(x.stride, s_out, kernel_size, dilation, cyclic)
    _check_weight(x, weight_kcd, kmap.volume)
    return SparseTensor(_KernelMapConv.apply(x.feats, weight_kcd, kmap), x.space, s_out)


def sparse_max_pool(x: SparseTensor, kernel_size: int, stride: int = 1, dilation: int = 1,
                    cyclic: bool = True) -> SparseTensor:
    """Max over the occupied voxels of each kernel window (outputs as in :func:`sparse_conv`)."""
    s_out = x.stride * stride
    kmap = x.space.conv_map(x.stride, s_out, kernel_size, dilation, cyclic)
    return SparseTensor(_KernelMapMaxPool.apply(x.feats, kmap), x.space, s_out)
