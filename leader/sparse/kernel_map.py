"""Kernel offsets and neighbour maps (which input feeds which output through which weight).

A map is stored per kernel offset as pairs ``(in_index, out_index)``, concatenated and split by
``ptr`` like CSR. Lookups hash voxel coordinates into sorted int64 keys and use
``torch.searchsorted``; along a cyclic axis the neighbour coordinate is taken modulo the period,
which equals the paper's cyclic padding (eq. cyclic_padding) without materialising padded points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch

from leader.errors import SparseError


def kernel_offsets(kernel_size: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """Offsets (K, 3) of a cubic kernel in kernel units, in itertools.product order.

    Odd sizes are centred (-(k-1)/2 .. (k-1)/2, like a dense conv with 'same' padding); even
    sizes run 0 .. k-1 (like a dense conv without padding, the MinkowskiEngine convention).
    """
    if kernel_size < 1:
        raise SparseError(f"kernel_size: expected >= 1, got {kernel_size}")
    first = -(kernel_size - 1) // 2 if kernel_size % 2 else 0
    axis = range(first, first + kernel_size)
    return torch.tensor(list(itertools.product(axis, axis, axis)), dtype=torch.int64,
                        device=device)


@dataclass(frozen=True)
class KernelMap:
    """Input/output index pairs per kernel offset.

    ``in_index[ptr[k]:ptr[k+1]]`` feed ``out_index[ptr[k]:ptr[k+1]]`` through weight ``k``.
    ``identity[k]`` marks an offset whose pairs are exactly ``arange(n_in) -> arange(n_out)``
    (the centre of a submanifold kernel), which the ops run as one dense matmul.
    """

    in_index: torch.Tensor
    out_index: torch.Tensor
    ptr: list[int]
    identity: list[bool]
    n_in: int
    n_out: int

    @property
    def volume(self) -> int:
        return len(self.ptr) - 1

    def pairs(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        lo, hi = self.ptr[k], self.ptr[k + 1]
        return self.in_index[lo:hi], self.out_index[lo:hi]

    def transposed(self) -> KernelMap:
        """The same pairs with inputs and outputs swapped (for the transposed operator)."""
        return KernelMap(self.out_index, self.in_index, self.ptr, self.identity, self.n_out,
                         self.n_in)


def build_kernel_map(
    query_keys_n: torch.Tensor,
    query_delta_nk: torch.Tensor,
    source_sorted_keys: torch.Tensor,
) -> KernelMap:
    """Look up ``query_keys + delta`` among the source keys; one pair list per offset column.

    ``query_delta_nk`` holds, per query row and kernel offset, the key difference to the wanted
    source coordinate (already wrapped along the cyclic axis by the caller).
    """
    n_query, volume = query_delta_nk.shape
    n_source = source_sorted_keys.shape[0]
    # Offset-major layout: each offset's queries are (nearly) sorted, so the binary searches
    # walk the source keys in order (cache friendly) and the pairs come out grouped by offset.
    wanted_kn = query_keys_n[None, :] + query_delta_nk.t()
    pos_kn = torch.searchsorted(source_sorted_keys, wanted_kn.reshape(-1)).view(volume, n_query)
    pos_kn = pos_kn.clamp_(max=max(n_source - 1, 0))
    if n_source:
        hit_kn = source_sorted_keys.index_select(0, pos_kn.reshape(-1)).view_as(pos_kn) == wanted_kn
    else:
        hit_kn = torch.zeros_like(wanted_kn, dtype=torch.bool)
    flat = torch.nonzero(hit_kn.reshape(-1)).squeeze(1)
    k_idx = torch.div(flat, n_query, rounding_mode="floor")
    in_index = pos_kn.reshape(-1).index_select(0, flat)
    counts = torch.bincount(k_idx, minlength=volume).tolist()
    ptr = [0, *itertools.accumulate(counts)]
    identity = [False] * volume
    return KernelMap(in_index, flat - k_idx * n_query, ptr, identity, n_source, n_query)
