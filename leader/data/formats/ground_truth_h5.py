"""Ground-truth pose files of the SGLoc release: ``velodyne_left_False.h5`` and QEOxford's.

Both hold two datasets: ``valid_timestamps`` int64 (N,) microseconds, strictly increasing, and
``poses`` (N, 12). The two layouts (:data:`LAYOUTS`) differ in dtype and column order:

* ``sgloc``    float64, row-major 3x4 [R | t]: translation in columns 3, 7, 11 (NCLT, Oxford).
* ``qeoxford`` float32, [R row-major (9) | t (3)] (QEOxford ``velodyne_left_calibrateFalse.h5``);
  its UTM northing (~5.7e6 m) is stored in 0.5 m float32 steps.

Readers return (timestamps int64 (N,), poses float64 (N, 4, 4)); rotations are checked to be
orthonormal within a tolerance and then projected onto SO(3) in float64, so a float32 file
yields rotations orthonormal to ~1e-15. Writers are atomic and byte-deterministic (no HDF5
object timestamps, contiguous layout, no compression, like the published files).
"""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numpy as np
from numpy.typing import ArrayLike

from leader.data.formats.base import (
    F64,
    I64,
    PathLike,
    as_poses,
    as_timestamps,
    check_rotations,
    check_strictly_increasing,
    format_error,
    project_rotations,
)
from leader.io import atomic_path

POSES_DATASET = "poses"
TIMESTAMPS_DATASET = "valid_timestamps"
SGLOC_FILENAME = "velodyne_left_False.h5"
QEOXFORD_FILENAME = "velodyne_left_calibrateFalse.h5"
#: Default orthonormality tolerance: float32 storage leaves errors of ~2.4e-7.
ROTATION_TOL = 1e-5


@dataclass(frozen=True)
class PoseLayout:
    """Where R and t sit in a 12-column pose row, and the stored dtype."""

    name: str
    dtype: str
    rotation_cols: tuple[int, ...]  # 9 columns, R row-major
    translation_cols: tuple[int, ...]  # 3 columns


LAYOUTS: dict[str, PoseLayout] = {
    "sgloc": PoseLayout("sgloc", "<f8", (0, 1, 2, 4, 5, 6, 8, 9, 10), (3, 7, 11)),
    "qeoxford": PoseLayout("qeoxford", "<f4", tuple(range(9)), (9, 10, 11)),
}


def _layout(name: str) -> PoseLayout:
    if name not in LAYOUTS:
        raise format_error(None, "layout", f"one of {sorted(LAYOUTS)}", repr(name))
    return LAYOUTS[name]


def rows_to_poses(rows_n12: ArrayLike, layout: str) -> F64:
    """(N, 12) stored rows -> (N, 4, 4) float64 poses (no validation)."""
    lay = _layout(layout)
    rows = np.asarray(rows_n12, dtype=np.float64)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = rows[:, list(lay.rotation_cols)].reshape(-1, 3, 3)
    T[:, :3, 3] = rows[:, list(lay.translation_cols)]
    return T


def poses_to_rows(poses_n44: F64, layout: str) -> np.ndarray:
    """(N, 4, 4) poses -> (N, 12) rows in the layout's column order and dtype."""
    lay = _layout(layout)
    rows = np.empty((len(poses_n44), 12))
    rows[:, list(lay.rotation_cols)] = poses_n44[:, :3, :3].reshape(-1, 9)
    rows[:, list(lay.translation_cols)] = poses_n44[:, :3, 3]
    return rows.astype(lay.dtype)


def _read_datasets(path: PathLike) -> tuple[np.ndarray, np.ndarray]:
    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise format_error(path, "file", "a readable HDF5 file", str(exc)) from exc
    with handle:
        for name in (POSES_DATASET, TIMESTAMPS_DATASET):
            if not isinstance(handle.get(name), h5py.Dataset):
                raise format_error(path, f"dataset '{name}'", "present", f"keys {list(handle)}")
        return handle[POSES_DATASET][()], handle[TIMESTAMPS_DATASET][()]


def read_pose_h5(
    path: PathLike, layout: str, *, rotation_tol: float = ROTATION_TOL, orthonormalize: bool = True
) -> tuple[I64, F64]:
    """Read and validate a ground-truth h5 file; returns (timestamps (N,), poses (N, 4, 4)).

    ``orthonormalize=False`` returns the stored values exactly (for re-writing excerpts).
    """
    rows, ts = _read_datasets(path)
    field_p, field_t = f"dataset '{POSES_DATASET}'", f"dataset '{TIMESTAMPS_DATASET}'"
    if rows.ndim != 2 or rows.shape[1] != 12 or rows.dtype.kind != "f":
        raise format_error(path, field_p, "float (N, 12) rows", f"{rows.dtype} {rows.shape}")
    if ts.ndim != 1 or ts.dtype.kind not in "iu" or len(ts) != len(rows):
        raise format_error(path, field_t, f"integer ({len(rows)},) timestamps",
                           f"{ts.dtype} {ts.shape}")
    check_strictly_increasing(ts, path, field_t)
    if not np.all(np.isfinite(rows)):
        raise format_error(path, field_p, "finite values", "NaN or infinity")
    poses = rows_to_poses(rows, layout)
    check_rotations(poses[:, :3, :3], rotation_tol, path, f"{field_p} ({layout} layout)")
    if orthonormalize and len(poses):
        poses[:, :3, :3] = project_rotations(poses[:, :3, :3])
    return ts.astype(np.int64), poses


def write_pose_h5(
    path: PathLike,
    timestamps: ArrayLike,
    poses: ArrayLike,
    layout: str,
    *,
    rotation_tol: float = ROTATION_TOL,
) -> None:
    """Validate and write (timestamps, poses) atomically in the given layout."""
    ts = as_timestamps(timestamps, path, "timestamps")
    T = as_poses(poses, path)
    if len(ts) != len(T):
        raise format_error(path, "timestamps", f"{len(T)} timestamps (one per pose)", len(ts))
    check_strictly_increasing(ts, path, "timestamps")
    check_rotations(T[:, :3, :3], rotation_tol, path, "poses")
    rows = poses_to_rows(T, layout)
    with atomic_path(path) as tmp, h5py.File(tmp, "w", libver="earliest") as handle:
        handle.create_dataset(POSES_DATASET, data=rows, track_times=False)
        handle.create_dataset(TIMESTAMPS_DATASET, data=ts.astype("<i8"), track_times=False)


def read_sgloc_h5(
    path: PathLike, *, rotation_tol: float = ROTATION_TOL, orthonormalize: bool = True
) -> tuple[I64, F64]:
    """Read a ``velodyne_left_False.h5`` (float64 row-major 3x4 poses)."""
    return read_pose_h5(path, "sgloc", rotation_tol=rotation_tol, orthonormalize=orthonormalize)


def write_sgloc_h5(path: PathLike, timestamps: ArrayLike, poses: ArrayLike) -> None:
    """Write a ``velodyne_left_False.h5`` (float64 row-major 3x4 poses)."""
    write_pose_h5(path, timestamps, poses, "sgloc")


def read_qeoxford_h5(
    path: PathLike, *, rotation_tol: float = ROTATION_TOL, orthonormalize: bool = True
) -> tuple[I64, F64]:
    """Read a QEOxford ``velodyne_left_calibrateFalse.h5`` (float32 [R | t] poses)."""
    return read_pose_h5(path, "qeoxford", rotation_tol=rotation_tol, orthonormalize=orthonormalize)


def write_qeoxford_h5(path: PathLike, timestamps: ArrayLike, poses: ArrayLike) -> None:
    """Write a QEOxford-layout file; poses are rounded to float32 (0.5 m steps at UTM northing)."""
    write_pose_h5(path, timestamps, poses, "qeoxford")
