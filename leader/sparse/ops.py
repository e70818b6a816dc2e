"""Sparse convolution, transposed convolution and max-pooling as autograd functions.

Convolution dataflow (no scatter-add): gather the inputs of all stored pairs at once, multiply
each offset's block by its weight into one pair buffer, then sum the pair rows of every output
with a sparse 0/1 matrix grouped by output (``KernelMap.by_output``). The identity offset of a
submanifold kernel is one dense matmul. The backward pass mirrors it: gather the output
gradients per pair, multiply by the transposed weights, sum per input with the grouping by
input; weight gradients are one matmul per offset. The gathers are recomputed, not stored, so
memory stays at the size of the features. Every sum runs over the kernel offsets in a fixed
order, so results do not depend on the order of the voxels (which an azimuth shift permutes).

Max-pooling takes, per output and channel, the maximum over the inputs of the map's dense
table (offsets in order, the first offset wins ties): a compiled loop on the CPU
(``cpu_kernels``), a gathered (outputs, offsets, channels) block elsewhere.
"""

from __future__ import annotations

import torch

from leader.errors import SparseError
from leader.sparse import cpu_kernels
from leader.sparse.kernel_map import KernelMap
from leader.sparse.tensor import SparseTensor


def _pair_products(rows_pc: torch.Tensor, weight_kcd: torch.Tensor, kmap: KernelMap
                   ) -> torch.Tensor:
    """Row p of the result is ``rows[p] @ W[k_p]`` for every stored pair (k_p its offset).

    ``weight_kcd`` must be contiguous: ``mm(out=...)`` with a transposed view is ~8x slower.
    """
    out_pd = rows_pc.new_empty(rows_pc.shape[0], weight_kcd.shape[2])
    for k in range(kmap.volume):
        lo, hi = kmap.ptr[k], kmap.ptr[k + 1]
        if hi > lo:
            torch.mm(rows_pc[lo:hi], weight_kcd[k], out=out_pd[lo:hi])
    return out_pd


def _add_sums(acc_mc: torch.Tensor, grouping, rows_pc: torch.Tensor) -> torch.Tensor:
    """``acc + M rows`` with M the 0/1 matrix summing the pair rows of each row of ``acc``.

    ``acc`` is a temporary of the caller and is overwritten (in place: an out-of-place addmm
    copies it first). MKL has no bf16 sparse product: on CPU a bf16 sum runs in float32
    (cuSPARSE has one).
    """
    if rows_pc.dtype == torch.bfloat16 and rows_pc.device.type == "cpu":
        with torch.autocast("cpu", enabled=False):
            out = acc_mc.float().addmm_(grouping.matrix(torch.float32), rows_pc.float())
        return out.to(torch.bfloat16)
    return acc_mc.addmm_(grouping.matrix(rows_pc.dtype), rows_pc)


def _compiled(x: torch.Tensor) -> torch.Tensor:
    """A dtype the compiled CPU loops take (bf16 -> float32)."""
    return x.float() if x.dtype == torch.bfloat16 else x


def _identity_offset(kmap: KernelMap) -> int | None:
    return kmap.identity.index(True) if any(kmap.identity) else None


class _KernelMapConv(torch.autograd.Function):
    """out[o] = sum_k sum_{(i, o) in map_k} feats[i] @ weight[k]."""

    @staticmethod
    def forward(ctx, feats_nc: torch.Tensor, weight_kcd: torch.Tensor, kmap: KernelMap
                ) -> torch.Tensor:
        centre = _identity_offset(kmap)
        out_md = (feats_nc @ weight_kcd[centre] if centre is not None else
                  feats_nc.new_zeros(kmap.n_out, weight_kcd.shape[2]))
        if kmap.num_pairs:
            y_pd = _pair_products(feats_nc.index_select(0, kmap.in_index),
                                  weight_kcd.contiguous(), kmap)
            out_md = _add_sums(out_md, kmap.by_output, y_pd)
        ctx.save_for_backward(feats_nc, weight_kcd)
        ctx.kmap = kmap
        return out_md

    @staticmethod
    def backward(ctx, grad_md: torch.Tensor):
        feats_nc, weight_kcd = ctx.saved_tensors
        kmap: KernelMap = ctx.kmap
        grad_md = grad_md.contiguous()
        need_x, need_w = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        centre = _identity_offset(kmap)
        grad_w = torch.zeros_like(weight_kcd) if need_w else None
        grad_x = None
        if need_x:
            grad_x = (grad_md @ weight_kcd[centre].t() if centre is not None else
                      torch.zeros_like(feats_nc))
        if need_w and centre is not None:
            grad_w[centre] = feats_nc.t() @ grad_md
        if kmap.num_pairs:
            g_pd = grad_md.index_select(0, kmap.out_index)
            if need_w:
                x_pc = feats_nc.index_select(0, kmap.in_index)
                for k in range(kmap.volume):
                    lo, hi = kmap.ptr[k], kmap.ptr[k + 1]
                    if hi > lo:
                        torch.mm(x_pc[lo:hi].t(), g_pd[lo:hi], out=grad_w[k])
            if need_x:
                gx_pc = _pair_products(g_pd, weight_kcd.transpose(1, 2).contiguous(), kmap)
                grad_x = _add_sums(grad_x, kmap.by_input, gx_pc)
        return grad_x, grad_w, None


_EMPTY_WINDOW = "max_pool: an output voxel has no input in its kernel window"


class _KernelMapMaxPool(torch.autograd.Function):
    """out[o, c] = max over (i, o) in the map of feats[i, c]; the gradient goes to the argmax."""

    @staticmethod
    def forward(ctx, feats_nc: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
        table_mk = kmap.table
        if feats_nc.device.type == "cpu":  # compiled loop: no (outputs, offsets, C) block
            # The loop is float32/64; a max is exact in float32, so bf16 goes through it.
            out_mc, src_mc = cpu_kernels.max_pool_forward(_compiled(feats_nc), table_mk)
            out_mc = out_mc.to(feats_nc.dtype)
            if bool((src_mc[:, 0] < 0).any()):  # the loop's mark of an empty window
                raise SparseError(_EMPTY_WINDOW)
        else:
            out_mc, src_mc = max_pool_gathered(feats_nc, table_mk)
        ctx.save_for_backward(src_mc)
        ctx.n_in = feats_nc.shape[0]
        return out_mc

    @staticmethod
    def backward(ctx, grad_mc: torch.Tensor):
        (src_mc,) = ctx.saved_tensors
        if grad_mc.device.type == "cpu":
            grad_nc = cpu_kernels.max_pool_backward(_compiled(grad_mc), src_mc, ctx.n_in)
            return grad_nc.to(grad_mc.dtype), None
        return max_pool_scatter_grad(grad_mc, src_mc, ctx.n_in), None


def max_pool_gathered(feats_nc: torch.Tensor, table_mk: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Max-pool forward off the CPU: (values, input row of each maximum), both (n_out, C).

    Gathers an (outputs, offsets, C) block; table entries equal to ``n_in`` (no input) read a
    row of -inf. The first maximum wins ties: the lowest offset, as the CPU loop.
    """
    if bool((table_mk == feats_nc.shape[0]).all(dim=1).any()):
        raise SparseError(_EMPTY_WINDOW)
    padded = torch.cat([feats_nc, feats_nc.new_full((1, feats_nc.shape[1]), float("-inf"))])
    out_mc, arg_mc = padded[table_mk].max(dim=1)
    return out_mc, table_mk.gather(1, arg_mc)


def max_pool_scatter_grad(grad_mc: torch.Tensor, src_mc: torch.Tensor, n_in: int
                          ) -> torch.Tensor:
    """Max-pool backward off the CPU: each output gradient added to its maximum's input row."""
    channels = grad_mc.shape[1]
    flat = src_mc * channels + torch.arange(channels, device=grad_mc.device)[None, :]
    grad_nc = grad_mc.new_zeros(n_in * channels)
    grad_nc.index_add_(0, flat.reshape(-1), grad_mc.reshape(-1))
    return grad_nc.view(n_in, channels)


def _check_weight(x: SparseTensor, weight_kcd: torch.Tensor, volume: int) -> None:
    if weight_kcd.ndim != 3 or weight_kcd.shape[0] != volume or \
            weight_kcd.shape[1] != x.num_channels:
        raise SparseError(f"weight: expected ({volume}, {x.num_channels}, C_out), got "
                          f"{tuple(weight_kcd.shape)}")


def _autocast_inputs(feats_nc: torch.Tensor, weight_kcd: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """Under autocast, both operands in its dtype (the kernels need one dtype; autocast does
    not reach inside a custom autograd function's ``mm(out=...)``)."""
    device = feats_nc.device.type
    if not torch.is_autocast_enabled(device):
        return feats_nc, weight_kcd
    dtype = torch.get_autocast_dtype(device)
    return feats_nc.to(dtype), weight_kcd.to(dtype)


def sparse_conv(x: SparseTensor, weight_kcd: torch.Tensor, kernel_size: int, stride: int = 1,
                dilation: int = 1, cyclic: bool = True) -> SparseTensor:
    """Sparse convolution; stride 1 is submanifold (outputs at the input voxels).

    With stride s the outputs are the input voxels coarsened to ``x.stride * s``. Along azimuth
    the neighbour lookup is modular when ``cyclic`` (paper eq. cyclic_padding).
    """
    s_out = x.stride * stride
    kmap = x.space.conv_map(x.stride, s_out, kernel_size, dilation, cyclic)
    _check_weight(x, weight_kcd, kmap.volume)
    return SparseTensor(_KernelMapConv.apply(*_autocast_inputs(x.feats, weight_kcd), kmap),
                        x.space, s_out)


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
    return SparseTensor(_KernelMapConv.apply(*_autocast_inputs(x.feats, weight_kcd), kmap),
                        x.space, s_out)


def sparse_max_pool(x: SparseTensor, kernel_size: int, stride: int = 1, dilation: int = 1,
                    cyclic: bool = True) -> SparseTensor:
    """Max over the occupied voxels of each kernel window (outputs as in :func:`sparse_conv`)."""
    s_out = x.stride * stride
    kmap = x.space.conv_map(x.stride, s_out, kernel_size, dilation, cyclic)
    return SparseTensor(_KernelMapMaxPool.apply(x.feats, kmap), x.space, s_out)
