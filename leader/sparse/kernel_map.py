"""Kernel offsets and neighbour maps (which input feeds which output through which weight).

A map stores its pairs ``(in_index, out_index)`` grouped by kernel offset (split by ``ptr``
like CSR), which is the order the per-offset matrix products want. For the reductions it also
keeps the same pairs grouped by output and by input (:class:`Grouping`), so the ops sum each
output (and, in the backward pass, each input) by a sparse-dense product instead of a
scatter-add, always in the fixed order of the kernel offsets. Lookups hash voxel coordinates
into sorted int64 keys and use ``torch.searchsorted``; along a cyclic axis the neighbour
coordinate is taken modulo the period, which equals the paper's cyclic padding (eq.
cyclic_padding) without materialising padded points.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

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


def index_dtype(count: int) -> torch.dtype:
    """int32 for CSR indices up to ``count`` where they fit, else int64."""
    return torch.int32 if count < 2**31 else torch.int64


@dataclass(frozen=True)
class Grouping:
    """The stored pairs grouped by the rows of one side: CSR ``(crow, col)``.

    ``col[crow[r]:crow[r + 1]]`` are the positions (into ``in_index`` / ``out_index``) of the
    pairs of row ``r``, in the order of their kernel offsets. Both are int32 while the pairs
    fit (MKL's sparse products take int32 indices: int64 ones are converted on every call).
    """

    crow: torch.Tensor
    col: torch.Tensor
    rows: int

    def __post_init__(self) -> None:
        want = index_dtype(self.col.shape[0])
        if self.crow.dtype != want or self.col.dtype != want:
            object.__setattr__(self, "crow", self.crow.to(want))
            object.__setattr__(self, "col", self.col.to(want))

    def matrix(self, dtype: torch.dtype) -> torch.Tensor:
        """The 0/1 matrix (rows, pairs) that sums the pair rows of each row."""
        ones = torch.ones(self.col.shape[0], dtype=dtype, device=self.col.device)
        with warnings.catch_warnings():  # "sparse CSR support is in beta"
            warnings.simplefilter("ignore", UserWarning)
            return torch.sparse_csr_tensor(self.crow, self.col, ones,
                                           (self.rows, self.col.shape[0]))

    @classmethod
    def of(cls, rows_p: torch.Tensor, offset_p: torch.Tensor, volume: int, rows: int
           ) -> Grouping:
        """Group pair positions by ``rows_p``, ties in offset order (one integer sort)."""
        order = torch.argsort(rows_p * volume + offset_p)
        counts = torch.bincount(rows_p, minlength=rows)
        crow = torch.zeros(rows + 1, dtype=torch.int64, device=rows_p.device)
        torch.cumsum(counts, 0, out=crow[1:])
        return cls(crow, order, rows)


@dataclass(frozen=True)
class KernelMap:
    """Input/output index pairs per kernel offset.

    ``in_index[ptr[k]:ptr[k+1]]`` feed ``out_index[ptr[k]:ptr[k+1]]`` through weight ``k``.
    ``identity[k]`` marks an offset whose pairs are exactly ``arange(n_in) -> arange(n_out)``
    (the centre of a submanifold kernel): its pairs are not stored (``ptr[k] == ptr[k+1]``)
    and the ops run it as one dense matmul.
    """

    in_index: torch.Tensor
    out_index: torch.Tensor
    ptr: list[int]
    identity: list[bool]
    n_in: int
    n_out: int

    def __post_init__(self) -> None:
        if any(self.identity) and self.n_in != self.n_out:
            raise SparseError("kernel map: an identity offset needs n_in == n_out")
        if any(i and self.ptr[k] != self.ptr[k + 1] for k, i in enumerate(self.identity)):
            raise SparseError("kernel map: identity offsets store no pairs")

    @property
    def volume(self) -> int:
        return len(self.ptr) - 1

    @property
    def num_pairs(self) -> int:
        """Stored pairs (those of the non-identity offsets)."""
        return self.ptr[-1]

    def pairs(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        if self.identity[k]:
            i = torch.arange(self.n_in, device=self.in_index.device)
            return i, i
        lo, hi = self.ptr[k], self.ptr[k + 1]
        return self.in_index[lo:hi], self.out_index[lo:hi]

    @cached_property
    def counts(self) -> list[int]:
        """Stored pairs per offset (0 for an identity offset)."""
        return [hi - lo for lo, hi in itertools.pairwise(self.ptr)]

    @cached_property
    def offset_index(self) -> torch.Tensor:
        """Kernel offset of every stored pair."""
        counts = torch.tensor(self.counts, device=self.in_index.device)
        return torch.repeat_interleave(torch.arange(self.volume, device=counts.device), counts)

    @cached_property
    def by_output(self) -> Grouping:
        return Grouping.of(self.out_index, self.offset_index, self.volume, self.n_out)

    @cached_property
    def by_input(self) -> Grouping:
        return Grouping.of(self.in_index, self.offset_index, self.volume, self.n_in)

    @cached_property
    def table(self) -> torch.Tensor:
        """(n_out, K) input row per output and offset; ``n_in`` where there is none."""
        t = torch.full((self.n_out, self.volume), self.n_in, dtype=torch.int64,
                       device=self.in_index.device)
        for k in range(self.volume):
            i, o = self.pairs(k)
            t[o, k] = i
        return t

    def transposed(self) -> KernelMap:
        """The same pairs with inputs and outputs swapped (for the transposed operator)."""
        t = KernelMap(self.out_index, self.in_index, self.ptr, self.identity, self.n_out,
                      self.n_in)
        for mine, theirs in (("by_output", "by_input"), ("by_input", "by_output")):
            if mine in self.__dict__:  # reuse a grouping that is already built
                t.__dict__[theirs] = self.__dict__[mine]
        return t

    @classmethod
    def concat(cls, maps: Sequence[KernelMap]) -> KernelMap:
        """The map of a batch whose inputs and outputs are those of ``maps`` one after another.

        Pairs stay grouped by offset: per offset, the pairs of scan 0, then of scan 1, ... The
        groupings are shifted, not rebuilt, so a batch of scans whose maps were built once
        reuses them in every epoch. Every array is moved by one gather over all the pairs.
        """
        first = maps[0]
        if any(m.identity != first.identity for m in maps):
            raise SparseError("kernel map concat: maps of different kernels")
        device = first.in_index.device
        in_off = list(itertools.accumulate([m.n_in for m in maps], initial=0))
        out_off = list(itertools.accumulate([m.n_out for m in maps], initial=0))
        base = list(itertools.accumulate([m.num_pairs for m in maps], initial=0))
        # Runs of pairs per (scan, offset): where each starts with the scans laid end to end
        # (scan-major, the source) and in the batch (offset-major, the destination).
        counts_bk = torch.tensor([m.counts for m in maps], dtype=torch.int64)
        ptr = [0, *itertools.accumulate(counts_bk.sum(0).tolist())]
        src_bk = torch.tensor([[base[b] + lo for lo in m.ptr[:-1]] for b, m in enumerate(maps)])
        dst_bk = torch.tensor(ptr[:-1])[None, :] + counts_bk.cumsum(0) - counts_bk
        shift_bk, counts_bk = (dst_bk - src_bk).to(device), counts_bk.to(device)
        total = ptr[-1]
        # Source position of every batch pair (runs in offset-major order), and the reverse.
        gather_p = torch.arange(total, device=device) + torch.repeat_interleave(
            -shift_bk.t().reshape(-1), counts_bk.t().reshape(-1), output_size=total)
        place_p = torch.arange(total, device=device) + torch.repeat_interleave(
            shift_bk.reshape(-1), counts_bk.reshape(-1), output_size=total)
        ins = torch.cat([m.in_index + in_off[b] for b, m in enumerate(maps)])
        outs = torch.cat([m.out_index + out_off[b] for b, m in enumerate(maps)])
        batch = cls(ins.index_select(0, gather_p), outs.index_select(0, gather_p), ptr,
                    first.identity, in_off[-1], out_off[-1])
        # A grouping lists pair positions: the scans' lists, moved to the batch's positions.
        dtype = index_dtype(total)
        place_p = place_p.to(dtype)
        for name, rows in (("by_output", out_off), ("by_input", in_off)):
            parts = [getattr(m, name) for m in maps]
            cols = torch.cat([g.col.to(dtype) + base[b] for b, g in enumerate(parts)])
            crow = torch.cat([g.crow[:-1].to(dtype) + base[b] for b, g in enumerate(parts)] +
                             [torch.tensor([total], dtype=dtype, device=device)])
            batch.__dict__[name] = Grouping(crow, place_p.index_select(0, cols), rows[-1])
        return batch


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
