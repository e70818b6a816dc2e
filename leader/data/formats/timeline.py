"""Pairing scan timestamps with a pose track: nearest row (as the references do) or SLERP.

Both functions take the track as (timestamps (M,) int64 increasing, poses (M, 4, 4)) and query
timestamps (N,) in the same unit (microseconds in every dataset here).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from leader.data.formats.base import F64, I64, PathLike, as_poses, as_timestamps, format_error
from leader.geometry import se3


def nearest_indices(track_ts: ArrayLike, query_ts: ArrayLike) -> I64:
    """Index of the nearest track timestamp for every query (ties go to the earlier row)."""
    ts = as_timestamps(track_ts, None, "track timestamps")
    q = as_timestamps(query_ts, None, "query timestamps")
    if ts.size == 0:
        raise format_error(None, "track timestamps", "a non-empty pose track", "0 rows")
    right = np.clip(np.searchsorted(ts, q, side="left"), 1, max(ts.size - 1, 1))
    left = right - 1
    if ts.size == 1:
        return np.zeros(q.size, dtype=np.int64)
    take_right = np.abs(ts[right] - q) < np.abs(q - ts[left])
    return np.where(take_right, right, left).astype(np.int64)


def nearest_poses(
    track_ts: ArrayLike,
    track_poses: ArrayLike,
    query_ts: ArrayLike,
    *,
    max_dt: int | None = None,
    source: PathLike | None = None,
) -> tuple[F64, I64]:
    """Poses of the nearest track rows and the time offsets |dt| to them.

    This is the pairing used by the public relocalization code for NCLT (no interpolation).
    ``max_dt`` (same unit as the timestamps) rejects queries too far from any row.
    """
    ts = as_timestamps(track_ts, source, "track timestamps")
    poses = as_poses(track_poses, source)
    idx = nearest_indices(ts, query_ts)
    dt = np.abs(ts[idx] - as_timestamps(query_ts, source, "query timestamps"))
    if max_dt is not None and dt.size and dt.max() > max_dt:
        i = int(np.argmax(dt))
        raise format_error(source, "query timestamps", f"a pose within {max_dt} of every query",
                           f"nearest pose {int(dt[i])} away at query index {i}")
    return poses[idx], dt


def interpolate_poses(
    track_ts: ArrayLike,
    track_poses: ArrayLike,
    query_ts: ArrayLike,
    *,
    max_gap: int | None = None,
    source: PathLike | None = None,
) -> F64:
    """Poses at the query times: SLERP on rotation, linear on translation
    (:func:`leader.geometry.se3.interpolate_poses_between`).

    Unlike the Oxford SDK, whose integer division floors the fraction to the lower pose, the
    fraction here is the exact (t - t0) / (t1 - t0) in float64. Queries outside the track, or
    inside a gap longer than ``max_gap`` between two rows, raise FormatError.
    """
    ts = as_timestamps(track_ts, source, "track timestamps")
    poses = as_poses(track_poses, source)
    q = as_timestamps(query_ts, source, "query timestamps")
    if q.size and (ts.size == 0 or q.min() < ts[0] or q.max() > ts[-1]):
        span = f"[{ts[0]}, {ts[-1]}]" if ts.size else "an empty track"
        raise format_error(source, "query timestamps", f"times inside the track {span}",
                           f"[{q.min()}, {q.max()}]")
    if q.size == 0:
        return np.empty((0, 4, 4))
    if ts.size == 1:  # every query equals the single row (checked above)
        return np.repeat(poses, q.size, axis=0)
    j = np.clip(np.searchsorted(ts, q, side="left"), 1, ts.size - 1)
    i = j - 1
    exact_i, exact_j = q == ts[i], q == ts[j]  # exact hits: copies, no quaternion round trip
    between = ~(exact_i | exact_j)
    gap = ts[j] - ts[i]
    if max_gap is not None and np.any(between & (gap > max_gap)):
        k = int(np.flatnonzero(between & (gap > max_gap))[0])
        raise format_error(source, "track timestamps", f"gaps <= {max_gap} around queries",
                           f"gap {int(gap[k])} at query index {k}")
    out = np.empty((q.size, 4, 4))
    out[exact_i] = poses[i[exact_i]]
    out[exact_j & ~exact_i] = poses[j[exact_j & ~exact_i]]
    if between.any():
        ib, jb = i[between], j[between]
        alpha = (q[between] - ts[ib]).astype(np.float64) / gap[between].astype(np.float64)
        out[between] = se3.interpolate_poses_between(poses[ib], poses[jb], alpha)
    return out
