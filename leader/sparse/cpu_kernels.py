"""Compiled CPU loops (numba) for the sparse ops whose torch form would materialise an
(outputs, offsets, channels) block: max-pooling forward and backward.

Each loop visits the kernel offsets of an output in their fixed order, so the result (and the
first-maximum tie rule) does not depend on the order of the voxels. Compiled once per dtype
and cached on disk; float32 and float64 both work (gradcheck runs in float64).
"""

from __future__ import annotations

import numba
import numpy as np
import torch

# Serial loops: ~1 ms per call here, and a thread pool of numba's beside torch's OpenMP pool
# oversubscribes the cores (measured: a 2-process run slowed down ~15x).
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


@_jit
def _max_pool_forward(x_nc, table_mk, out_mc, src_mc):
    """out[o, c] = max_k x[table[o, k], c] over the offsets with an input (table < n)."""
    n_out, volume = table_mk.shape
    n_in, channels = x_nc.shape
    for o in range(n_out):
        for c in range(channels):
            out_mc[o, c] = -np.inf
            src_mc[o, c] = -1
        for k in range(volume):
            i = table_mk[o, k]
            if i < n_in:
                for c in range(channels):
                    v = x_nc[i, c]
                    if v > out_mc[o, c] or src_mc[o, c] < 0:  # strict: the first offset wins
                        out_mc[o, c] = v
                        src_mc[o, c] = i


@_jit
def _max_pool_backward(grad_mc, src_mc, grad_nc):
    """grad_in[src[o, c], c] += grad[o, c], outputs in order."""
    n_out, channels = grad_mc.shape
    for o in range(n_out):
        for c in range(channels):
            grad_nc[src_mc[o, c], c] += grad_mc[o, c]


def max_pool_forward(x_nc: torch.Tensor, table_mk: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """(values, input row of each maximum), both (n_out, C)."""
    x = x_nc.detach().contiguous()
    out = x.new_empty(table_mk.shape[0], x.shape[1])
    src = torch.empty(out.shape, dtype=torch.int64)
    _max_pool_forward(x.numpy(), table_mk.contiguous().numpy(), out.numpy(), src.numpy())
    return out, src


def max_pool_backward(grad_mc: torch.Tensor, src_mc: torch.Tensor, n_in: int) -> torch.Tensor:
    grad = grad_mc.contiguous()
    out = grad.new_zeros(n_in, grad.shape[1])
    _max_pool_backward(grad.numpy(), src_mc.numpy(), out.numpy())
    return out
