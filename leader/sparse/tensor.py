"""Sparse tensors and the coordinate space they share.

A :class:`CoordinateSpace` owns the voxel coordinates of one batch at every stride and caches
the neighbour maps between them, so each map is built once per forward pass and reused by every
layer with the same (stride, kernel, dilation). A :class:`SparseTensor` is features plus a
stride inside a space.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from leader.errors import SparseError
from leader.sparse.kernel_map import KernelMap, build_kernel_map, kernel_offsets

AZIMUTH = 1  # column of the cyclic axis in [batch, azimuth, radial, height]


class _KeyCodec:
    """Bijective int64 keys of 4-D coordinates inside a box with a margin for kernel offsets."""

    def __init__(self, coords_n4: torch.Tensor, margin: int) -> None:
        lo_4 = coords_n4.min(dim=0).values - margin
        hi_4 = coords_n4.max(dim=0).values + margin
        lo_4[0], hi_4[0] = coords_n4[:, 0].min(), coords_n4[:, 0].max()  # batch: no margin
        size_4 = (hi_4 - lo_4 + 1).tolist()
        total = 1
        for s in size_4:
            total *= s
        if total >= 2**62:
            raise SparseError(f"coordinates span too large a box for int64 keys: {size_4}")
        self.lo_4 = lo_4
        self.hi_4 = hi_4
        self.margin = margin
        mult = [size_4[1] * size_4[2] * size_4[3], size_4[2] * size_4[3], size_4[3], 1]
        self.mult_4 = torch.tensor(mult, dtype=torch.int64, device=coords_n4.device)

    def encode(self, coords_n4: torch.Tensor) -> torch.Tensor:
        return ((coords_n4 - self.lo_4) * self.mult_4).sum(dim=1)

    def decode(self, keys_n: torch.Tensor) -> torch.Tensor:
        cols = []
        rest = keys_n
        for m in self.mult_4.tolist():
            cols.append(torch.div(rest, m, rounding_mode="floor"))
            rest = rest - cols[-1] * m
        return torch.stack(cols, dim=1) + self.lo_4


@dataclass
class _Level:
    coords_n4: torch.Tensor  # sorted by key
    keys_n: torch.Tensor  # ascending


class CoordinateSpace:
    """Voxel coordinates of a batch at every stride, with cached neighbour maps.

    ``period`` is the number of azimuth bins at stride 1 (L_x); ``None`` disables every cyclic
    lookup. Coordinates are ``[batch, azimuth, radial, height]`` int64 in stride-1 units.
    """

    def __init__(self, coords_n4: torch.Tensor, period: int | None, margin: int = 4096) -> None:
        _check_coords(coords_n4, period)
        self.period = period
        self.device = coords_n4.device
        self._codec = _KeyCodec(coords_n4, margin)
        keys_n = self._codec.encode(coords_n4)
        sorted_keys, order = torch.sort(keys_n)
        if sorted_keys.numel() > 1 and bool((sorted_keys[1:] == sorted_keys[:-1]).any()):
            raise SparseError("coords: duplicate voxel coordinates (voxelize first)")
        self.input_order = order  # sorted position -> row of the coordinates given
        self._levels: dict[int, _Level] = {1: _Level(coords_n4[order], sorted_keys)}
        self._maps: dict[tuple, KernelMap] = {}

    @property
    def batch_size(self) -> int:
        return int(self._levels[1].coords_n4[:, 0].max().item()) + 1 if self.num(1) else 0

    def num(self, stride: int) -> int:
        return self.coords(stride).shape[0]

    def coords(self, stride: int) -> torch.Tensor:
        """Sorted unique coordinates at ``stride`` (downsampled from stride 1 on first use)."""
        if stride not in self._levels:
            self._levels[stride] = self._downsample(stride)
        return self._levels[stride].coords_n4

    def _downsample(self, stride: int) -> _Level:
        if self.period is not None and self.period % stride:
            raise SparseError(f"stride {stride} does not divide the azimuth period {self.period}")
        c_n4 = self._levels[1].coords_n4.clone()
        c_n4[:, 1:] = torch.div(c_n4[:, 1:], stride, rounding_mode="floor") * stride
        keys_n = torch.unique(self._codec.encode(c_n4), sorted=True)
        return _Level(self._codec.decode(keys_n), keys_n)

    def has(self, stride: int) -> bool:
        return stride in self._levels

    def warm(self, keys: Sequence[tuple]) -> CoordinateSpace:
        """Build the maps named by ``keys`` (from :meth:`BatchedSpace.map_keys`) now, with the
        groupings that a batch's :meth:`KernelMap.concat` shifts (else built by the step)."""
        for kind, *args in keys:
            kmap = getattr(self, f"{kind}_map")(*args)
            kmap.by_output, kmap.by_input  # noqa: B018 (cached properties, built here)
        return self

    def conv_map(self, s_in: int, s_out: int, kernel: int, dilation: int, cyclic: bool
                 ) -> KernelMap:
        """Map of a convolution: output at c feeds from input at c + o * dilation * s_in."""
        key = ("conv", s_in, s_out, kernel, dilation, cyclic)
        if key not in self._maps:
            self._maps[key] = self._build_conv_map(s_in, s_out, kernel, dilation, cyclic)
        return self._maps[key]

    def transpose_map(self, s_in: int, s_out: int, kernel: int, dilation: int, cyclic: bool
                      ) -> KernelMap:
        """Map of a transposed conv: input at c adds to output c + o * dilation * s_out.

        That is the map of the convolution from the output level to the input level, with
        inputs and outputs swapped.
        """
        key = ("transpose", s_in, s_out, kernel, dilation, cyclic)
        if key not in self._maps:
            self._maps[key] = self.conv_map(s_out, s_in, kernel, dilation, cyclic).transposed()
        return self._maps[key]

    def _build_conv_map(self, s_in: int, s_out: int, kernel: int, dilation: int,
                        cyclic: bool) -> KernelMap:
        if dilation == 1 and kernel > 1 and s_out == kernel * s_in:
            return self._partition_map(s_in, s_out, kernel)
        offsets_k3 = kernel_offsets(kernel, self.device) * (dilation * s_in)
        if s_out == s_in and kernel % 2 == 1:
            return self._symmetric_map(s_in, offsets_k3, cyclic)
        centre = [bool((o == 0).all()) and s_in == s_out for o in offsets_k3.cpu()]
        if not any(centre):
            return self._lookup(s_out, s_in, offsets_k3, cyclic)
        # The zero offset of a stride-1 map pairs every voxel with itself: not looked up.
        rest = self._lookup(s_out, s_in, offsets_k3[[not c for c in centre]], cyclic)
        return _insert_identity(rest, centre.index(True))

    def _partition_map(self, s_in: int, s_out: int, kernel: int) -> KernelMap:
        """Kernel == stride: every input voxel has exactly one parent, found without search.

        The window of a parent never crosses the azimuth seam (the period is a multiple of the
        output stride), so cyclic and non-cyclic maps coincide.
        """
        fine_n4 = self.coords(s_in)
        parent_n4 = fine_n4.clone()
        parent_n4[:, 1:] = torch.div(fine_n4[:, 1:], s_out, rounding_mode="floor") * s_out
        out_n = torch.searchsorted(self._level(s_out).keys_n, self._codec.encode(parent_n4))
        rel_n3 = torch.div(fine_n4[:, 1:] - parent_n4[:, 1:], s_in, rounding_mode="floor")
        k_n = (rel_n3[:, 0] * kernel + rel_n3[:, 1]) * kernel + rel_n3[:, 2]
        order = torch.argsort(k_n, stable=True)
        counts = torch.bincount(k_n, minlength=kernel**3).tolist()
        return KernelMap(order, out_n.index_select(0, order), _ptr(counts),
                         [False] * kernel**3, fine_n4.shape[0], self.num(s_out))

    def _symmetric_map(self, stride: int, offsets_k3: torch.Tensor, cyclic: bool) -> KernelMap:
        """Submanifold map from half the offsets: offset -o is offset o with pairs swapped."""
        volume = offsets_k3.shape[0]
        centre = volume // 2
        half = self._lookup(stride, stride, offsets_k3[centre + 1:], cyclic)
        ins, outs, counts = [], [], []
        for k in range(volume):
            if k == centre:
                i = o = half.in_index[:0]
            elif k > centre:
                i, o = half.pairs(k - centre - 1)
            else:
                o, i = half.pairs(volume - 1 - k - centre - 1)
            ins.append(i)
            outs.append(o)
            counts.append(i.numel())
        n = self.num(stride)
        identity = [k == centre for k in range(volume)]
        return KernelMap(torch.cat(ins), torch.cat(outs), _ptr(counts), identity, n, n)

    def _level(self, stride: int) -> _Level:
        self.coords(stride)
        return self._levels[stride]

    def _lookup(self, s_query: int, s_source: int, offsets_k3: torch.Tensor, cyclic: bool
                ) -> KernelMap:
        """Hash lookup of every query voxel moved by every offset (modular along azimuth)."""
        if offsets_k3.numel() and int(offsets_k3.abs().max()) > self._codec.margin:
            raise SparseError(f"kernel offsets exceed the coordinate margin {self._codec.margin}")
        query_n4 = self.coords(s_query)
        source = self._level(s_source)
        mult_4 = self._codec.mult_4
        delta_nk = (offsets_k3[:, 1:] * mult_4[2:]).sum(dim=1)[None, :].expand(
            query_n4.shape[0], -1)
        a_n1 = query_n4[:, AZIMUTH : AZIMUTH + 1]
        moved_nk = a_n1 + offsets_k3[None, :, 0]
        if cyclic and self.period is not None:
            moved_nk = torch.remainder(moved_nk, self.period)
        delta_nk = delta_nk + (moved_nk - a_n1) * mult_4[AZIMUTH]
        return build_kernel_map(self._codec.encode(query_n4), delta_nk, source.keys_n)

class BatchedSpace:
    """A batch of single-scan spaces laid end to end (scan b gets batch index b).

    Its levels and maps are concatenations of the scans' own, which each scan builds once and
    keeps: a training loop that holds one space per scan rebuilds no neighbour map after the
    first epoch. Sorted order is (batch, azimuth, radial, height), so concatenation keeps it.
    """

    def __init__(self, spaces: Sequence[CoordinateSpace]) -> None:
        if not spaces:
            raise SparseError("BatchedSpace: expected at least one scan")
        if any(sp.batch_size != 1 for sp in spaces):
            raise SparseError("BatchedSpace: every member must hold one scan (batch index 0)")
        if len({sp.period for sp in spaces}) != 1 or len({sp.device for sp in spaces}) != 1:
            raise SparseError("BatchedSpace: members differ in period or device")
        self.spaces = list(spaces)
        self.period = spaces[0].period
        self.device = spaces[0].device
        offsets = list(itertools.accumulate([sp.num(1) for sp in spaces], initial=0))
        self.input_order = torch.cat([sp.input_order + o
                                      for sp, o in zip(spaces, offsets[:-1], strict=True)])
        self._coords: dict[int, torch.Tensor] = {}
        self._maps: dict[tuple, KernelMap] = {}

    @property
    def batch_size(self) -> int:
        return len(self.spaces)

    def num(self, stride: int) -> int:
        return sum(sp.num(stride) for sp in self.spaces)

    def has(self, stride: int) -> bool:
        return stride in self._coords or all(sp.has(stride) for sp in self.spaces)

    def coords(self, stride: int) -> torch.Tensor:
        if stride not in self._coords:
            parts = []
            for b, sp in enumerate(self.spaces):
                c_n4 = sp.coords(stride).clone()
                c_n4[:, 0] = b
                parts.append(c_n4)
            self._coords[stride] = torch.cat(parts)
        return self._coords[stride]

    def conv_map(self, s_in: int, s_out: int, kernel: int, dilation: int, cyclic: bool
                 ) -> KernelMap:
        return self._concat(("conv", s_in, s_out, kernel, dilation, cyclic))

    def transpose_map(self, s_in: int, s_out: int, kernel: int, dilation: int, cyclic: bool
                      ) -> KernelMap:
        return self._concat(("transpose", s_in, s_out, kernel, dilation, cyclic))

    def map_keys(self) -> tuple[tuple, ...]:
        """The maps used so far, as keys for :meth:`CoordinateSpace.warm`."""
        return tuple(self._maps)

    def _concat(self, key: tuple) -> KernelMap:
        if key not in self._maps:
            kind, *args = key
            self._maps[key] = KernelMap.concat([getattr(sp, f"{kind}_map")(*args)
                                                for sp in self.spaces])
        return self._maps[key]


Space = CoordinateSpace | BatchedSpace


def _ptr(counts: list[int]) -> list[int]:
    return [0, *itertools.accumulate(counts)]


def _insert_identity(kmap: KernelMap, centre: int) -> KernelMap:
    """``kmap`` with an identity offset (no stored pairs) inserted at position ``centre``."""
    sizes = [kmap.ptr[k + 1] - kmap.ptr[k] for k in range(kmap.volume)]
    sizes.insert(centre, 0)
    identity = [k == centre for k in range(kmap.volume + 1)]
    return KernelMap(kmap.in_index, kmap.out_index, _ptr(sizes), identity, kmap.n_in,
                     kmap.n_out)


def _check_coords(coords_n4: torch.Tensor, period: int | None) -> None:
    if coords_n4.dtype != torch.int64 or coords_n4.ndim != 2 or coords_n4.shape[1] != 4:
        raise SparseError(f"coords: expected an int64 (N, 4) tensor [batch, azimuth, radial, "
                          f"height], got {tuple(coords_n4.shape)} {coords_n4.dtype}")
    if coords_n4.shape[0] == 0:
        raise SparseError("coords: empty coordinate set")
    if bool((coords_n4[:, 0] < 0).any()):
        raise SparseError("coords: batch indices must be >= 0")
    if period is not None:
        a = coords_n4[:, AZIMUTH]
        if period < 1 or bool((a < 0).any()) or bool((a >= period).any()):
            raise SparseError(f"coords: azimuth indices must lie in [0, {period})")


@dataclass
class SparseTensor:
    """Features of the occupied voxels of ``space`` at ``stride`` (rows follow its sorted order)."""

    feats: torch.Tensor
    space: Space
    stride: int = 1

    def __post_init__(self) -> None:
        n = self.space.num(self.stride)
        if self.feats.ndim != 2 or self.feats.shape[0] != n:
            raise SparseError(f"feats: expected ({n}, C) for stride {self.stride}, got "
                              f"{tuple(self.feats.shape)}")

    @classmethod
    def from_coords(cls, coords_n4: torch.Tensor, feats_nc: torch.Tensor,
                    period: int | None) -> SparseTensor:
        """Build a stride-1 tensor; rows are re-ordered by key (see ``space.input_order``)."""
        space = CoordinateSpace(coords_n4, period)
        if feats_nc.shape[0] != coords_n4.shape[0]:
            raise SparseError(f"feats: {feats_nc.shape[0]} rows for {coords_n4.shape[0]} coords")
        return cls(feats_nc[space.input_order], space, 1)

    @property
    def coords(self) -> torch.Tensor:
        return self.space.coords(self.stride)

    @property
    def num_channels(self) -> int:
        return self.feats.shape[1]

    def with_feats(self, feats: torch.Tensor) -> SparseTensor:
        return SparseTensor(feats, self.space, self.stride)


def cat_features(*tensors: SparseTensor) -> SparseTensor:
    """Concatenate channels of tensors that share a space and stride."""
    first = tensors[0]
    for t in tensors[1:]:
        if t.space is not first.space or t.stride != first.stride:
            raise SparseError("cat_features: tensors must share the coordinate space and stride")
    return first.with_feats(torch.cat([t.feats for t in tensors], dim=1))
