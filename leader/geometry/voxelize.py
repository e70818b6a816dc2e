"""Voxelization of projected points: one representative per occupied voxel (paper Sec. 3.2).

Index conventions (shared by the model and inference, see ``voxel_centres``):

- axis 0 is the cyclic azimuth axis, axis 1 the horizontal range, axis 2 the height;
- the index of a coordinate ``p`` is ``floor(p / delta)``; the azimuth index is then taken
  modulo ``azimuth_bins`` (L_x) so that it lies in [0, L_x) (the authors' code keeps [-L_x/2,
  L_x/2); both describe the same angles because L_x bins span exactly 2 pi);
- voxels come out sorted by (azimuth, range, height) index.

Determinism: the representative of a voxel is a function of the SET of input rows, never of
their order. Rows are put into a canonical order (voxel, reduce key, coordinates, extra
tie-break columns) with one integer argsort of a composite key plus a lexsort of the rare
rows that tie on it; "nearest" takes the first row of each voxel, "mean" sums in that order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import GeometryError
from leader.geometry.se3 import as_points

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

REDUCE_MODES = ("nearest", "mean")
_COMPOSITE_BITS = 62  # keep composite keys clear of the int64 sign bit
_MIN_QUANT_BITS = 16  # below this the composite key would tie too often: use a full lexsort
_MAX_QUANT_BITS = 40


@dataclass(frozen=True)
class VoxelGrid:
    """Occupied voxels of a projected point set, M voxels from N points.

    ``values_m3`` are the representatives' projected coordinates with the azimuth wrapped to
    [0, L_x * delta): the kept point's ("nearest") or the voxel mean ("mean").
    ``point_index_m`` is the input row kept per voxel ("nearest"), None for "mean".
    ``inverse_n`` maps each input row to its voxel; ``order_n`` / ``starts_m`` give the
    canonical row order, grouped by voxel, used by :meth:`gather`.
    """

    coords_m3: I64
    values_m3: F64
    point_index_m: I64 | None
    inverse_n: I64
    counts_m: I64
    order_n: I64
    starts_m: I64
    voxel_size: float
    azimuth_bins: int
    reduce: str

    @property
    def num_voxels(self) -> int:
        return int(self.coords_m3.shape[0])

    def gather(self, values_nk: ArrayLike) -> NDArray:
        """Per-voxel value of a per-point attribute (N, ...) with this grid's reduction.

        "nearest" returns the kept point's value (dtype preserved); "mean" returns the float64
        mean summed in the canonical order (bit-exact for attributes used as tie-break columns).
        """
        vals = np.asarray(values_nk)
        if vals.shape[:1] != self.inverse_n.shape:
            raise GeometryError(
                f"values_nk: expected {self.inverse_n.shape[0]} rows, got shape {vals.shape}"
            )
        return _reduce_rows(vals, self.point_index_m, self.order_n, self.starts_m, self.counts_m)


def _reduce_rows(
    vals: NDArray, point_index_m: I64 | None, order_n: I64, starts_m: I64, counts_m: I64
) -> NDArray:
    """Kept row per voxel (point_index given) or float64 mean in the canonical order."""
    if point_index_m is not None:
        return np.take(vals, point_index_m, axis=0)  # np.take: much faster than vals[idx]
    if len(starts_m) == 0:
        return np.zeros((0, *vals.shape[1:]), dtype=np.float64)
    sums = np.add.reduceat(np.take(vals, order_n, axis=0).astype(np.float64), starts_m, axis=0)
    return sums / counts_m.reshape((-1,) + (1,) * (vals.ndim - 1))


def voxel_centres(coords_m3: ArrayLike, voxel_size: float, stride: int = 1) -> F64:
    """Centre of voxels in projected metres: ``(coords + stride / 2) * delta`` (float64).

    ``coords`` are base-resolution indices; at tensor stride ``stride`` they are multiples of
    ``stride`` and a voxel covers ``stride`` base voxels per axis. Feed the result to
    :func:`leader.geometry.cylindrical.unproject` for eq. inv_proj.
    """
    coords = np.asarray(coords_m3)
    if coords.ndim != 2 or coords.shape[1] != 3:
        raise GeometryError(f"coords_m3: expected shape (M, 3), got {coords.shape}")
    return (coords.astype(np.float64) + stride / 2.0) * float(voxel_size)


def voxel_indices(proj_n3: F64, voxel_size: float, azimuth_bins: int) -> tuple[I64, F64, I64]:
    """(wrapped index (N, 3), position inside the voxel in [0, 1)^3, unwrapped azimuth index)."""
    scaled_n3 = proj_n3 / voxel_size
    if len(scaled_n3) and np.abs(scaled_n3).max() >= 2.0**52:  # beyond exact integer floats
        raise GeometryError(f"proj_n3: coordinates too large for voxel_size {voxel_size}")
    raw_n3 = np.floor(scaled_n3)
    # x - floor(x) can round up to 1.0 for tiny negative x: keep it inside the voxel.
    frac_n3 = np.minimum(scaled_n3 - raw_n3, np.nextafter(1.0, 0.0))
    keys_n3 = raw_n3.astype(np.int64)
    raw_azimuth_n = keys_n3[:, 0].copy()
    keys_n3[:, 0] %= azimuth_bins  # numpy's % of int64 by a positive int is non-negative
    return keys_n3, frac_n3, raw_azimuth_n


def _flat_keys(keys_n3: I64, azimuth_bins: int) -> I64:
    """Scalar key per row whose order is the lexicographic (azimuth, range, height) order."""
    lo_1, lo_2 = keys_n3[:, 1].min(), keys_n3[:, 2].min()
    span_1 = int(keys_n3[:, 1].max() - lo_1) + 1
    span_2 = int(keys_n3[:, 2].max() - lo_2) + 1
    if azimuth_bins * span_1 * span_2 >= 2**_COMPOSITE_BITS:
        raise GeometryError(
            f"proj_n3: voxel index range too large ({azimuth_bins} x {span_1} x {span_2})"
        )
    return (keys_n3[:, 0] * span_1 + (keys_n3[:, 1] - lo_1)) * span_2 + (keys_n3[:, 2] - lo_2)


def canonical_order(flat_n: I64, primary_n: F64, tiebreak_nk: F64) -> I64:
    """Permutation sorting rows by (flat, primary, tiebreak columns...) lexicographically.

    ``primary_n`` must lie in [0, 1]. One argsort of ``flat << b | floor(primary * 2^b)``,
    then a lexsort of only the rows that tie on that composite key.
    """
    flat_bits = int(flat_n.max()).bit_length()
    quant_bits = min(_COMPOSITE_BITS - flat_bits, _MAX_QUANT_BITS)
    if quant_bits < _MIN_QUANT_BITS:
        return np.lexsort((*tiebreak_nk.T[::-1], primary_n, flat_n))
    levels = 2**quant_bits
    quant_n = np.minimum((primary_n * levels).astype(np.int64), levels - 1)
    composite_n = (flat_n << quant_bits) | quant_n
    order_n = np.argsort(composite_n)
    sorted_n = composite_n[order_n]
    same = sorted_n[1:] == sorted_n[:-1]
    if same.any():
        tied = np.zeros(len(order_n), dtype=bool)
        tied[1:] |= same
        tied[:-1] |= same
        pos = np.flatnonzero(tied)
        rows = order_n[pos]
        tied_cols = np.take(tiebreak_nk, rows, axis=0).T[::-1]
        sub = np.lexsort((*tied_cols, primary_n[rows], sorted_n[pos]))
        order_n[pos] = rows[sub]
    return order_n


def _wrap_azimuth(proj_n3: F64, keys_n3: I64, raw_azimuth_n: I64, voxel_size: float) -> F64:
    """Projected coordinates with the azimuth moved by whole turns into [0, L_x * delta)."""
    wrapped_n3 = proj_n3.copy()
    shift_n = keys_n3[:, 0] - raw_azimuth_n
    moved = shift_n != 0
    wrapped_n3[moved, 0] += shift_n[moved] * voxel_size
    return wrapped_n3


def _check_inputs(proj_n3: ArrayLike, voxel_size: float, azimuth_bins: int, reduce: str) -> F64:
    if reduce not in REDUCE_MODES:
        raise GeometryError(f"reduce: expected one of {REDUCE_MODES}, got {reduce!r}")
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise GeometryError(f"voxel_size: expected a finite value > 0, got {voxel_size}")
    if int(azimuth_bins) != azimuth_bins or azimuth_bins < 1:
        raise GeometryError(f"azimuth_bins: expected a positive integer, got {azimuth_bins}")
    return as_points(proj_n3, "proj_n3")


def _empty_grid(voxel_size: float, azimuth_bins: int, reduce: str) -> VoxelGrid:
    empty_i = np.zeros(0, dtype=np.int64)
    return VoxelGrid(
        coords_m3=np.zeros((0, 3), dtype=np.int64),
        values_m3=np.zeros((0, 3)),
        point_index_m=empty_i if reduce == "nearest" else None,
        inverse_n=empty_i,
        counts_m=empty_i,
        order_n=empty_i,
        starts_m=empty_i,
        voxel_size=float(voxel_size),
        azimuth_bins=int(azimuth_bins),
        reduce=reduce,
    )


def _tiebreak_columns(wrapped_n3: F64, tiebreak_nk: ArrayLike | None) -> F64:
    if tiebreak_nk is None:
        return wrapped_n3
    extra = np.asarray(tiebreak_nk, dtype=np.float64)
    extra = extra.reshape(len(extra), -1)
    if extra.shape[0] != wrapped_n3.shape[0]:
        raise GeometryError(
            f"tiebreak_nk: expected {wrapped_n3.shape[0]} rows, got shape {extra.shape}"
        )
    return np.hstack([wrapped_n3, extra])


def voxelize(
    proj_n3: ArrayLike,
    voxel_size: float,
    azimuth_bins: int,
    reduce: str = "nearest",
    tiebreak_nk: ArrayLike | None = None,
) -> VoxelGrid:
    """Quantise projected points with cell size delta, keeping one representative per voxel.

    "nearest" keeps the point nearest to the voxel centre (ties: smallest wrapped projected
    coordinates lexicographically, then ``tiebreak_nk`` columns, e.g. intensity); "mean"
    averages the voxel's points. Pass every per-point attribute you will :meth:`gather` as
    ``tiebreak_nk`` to make the result bit-identical under any permutation of the input.
    """
    pts_n3 = _check_inputs(proj_n3, voxel_size, azimuth_bins, reduce)
    if len(pts_n3) == 0:
        return _empty_grid(voxel_size, azimuth_bins, reduce)
    keys_n3, frac_n3, raw_azimuth_n = voxel_indices(pts_n3, voxel_size, azimuth_bins)
    wrapped_n3 = _wrap_azimuth(pts_n3, keys_n3, raw_azimuth_n, voxel_size)
    flat_n = _flat_keys(keys_n3, azimuth_bins)
    if reduce == "nearest":  # squared distance to the centre, in voxel units, scaled to [0, 1]
        primary_n = np.sum((frac_n3 - 0.5) ** 2, axis=1) / 0.75
    else:
        primary_n = frac_n3[:, 0]
    order_n = canonical_order(flat_n, primary_n, _tiebreak_columns(wrapped_n3, tiebreak_nk))
    flat_sorted = flat_n[order_n]
    first = np.ones(len(order_n), dtype=bool)
    first[1:] = flat_sorted[1:] != flat_sorted[:-1]
    starts_m = np.flatnonzero(first)
    counts_m = np.diff(np.append(starts_m, len(order_n)))
    inverse_n = np.empty(len(order_n), dtype=np.int64)
    inverse_n[order_n] = np.cumsum(first) - 1
    point_index_m = order_n[starts_m] if reduce == "nearest" else None
    values_m3 = _reduce_rows(wrapped_n3, point_index_m, order_n, starts_m, counts_m)
    return VoxelGrid(
        coords_m3=np.take(keys_n3, order_n[starts_m], axis=0),
        values_m3=values_m3,
        point_index_m=point_index_m,
        inverse_n=inverse_n,
        counts_m=counts_m,
        order_n=order_n,
        starts_m=starts_m,
        voxel_size=float(voxel_size),
        azimuth_bins=int(azimuth_bins),
        reduce=reduce,
    )
