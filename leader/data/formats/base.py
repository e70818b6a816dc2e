"""Pieces shared by the format modules: the scan record, error messages, CSV parsing, batches.

Every reader raises :class:`leader.errors.FormatError` with a message naming the file, the field
and what was expected, so that a broken dataset file is found without a debugger.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import FormatError

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
PathLike = str | os.PathLike[str]


class Scan(NamedTuple):
    """One LiDAR scan in its sensor frame.

    ``points`` (N, 3) float64 metres; ``intensity`` (N,) in the file's raw unit (uint8 for NCLT,
    float32 reflectance for Oxford); ``laser_id`` (N,) uint8 when the format stores it.
    """

    points: F64
    intensity: NDArray
    laser_id: NDArray[np.uint8] | None = None


def format_error(path: PathLike | None, field: str, expected: str, got: object) -> FormatError:
    """A FormatError whose message names the file, the field, the expectation and the value."""
    where = str(path) if path is not None else "<memory>"
    return FormatError(f"{where}: {field}: expected {expected}, got {got}")


def check_strictly_increasing(ts_n: NDArray, path: PathLike | None, field: str) -> None:
    """Raise FormatError at the first timestamp that does not increase."""
    bad = np.flatnonzero(np.diff(ts_n) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise format_error(
            path, field, "strictly increasing timestamps",
            f"{int(ts_n[i - 1])} then {int(ts_n[i])} at index {i}",
        )


def as_timestamps(ts: ArrayLike, path: PathLike | None, field: str) -> I64:
    """Integer timestamps as a 1-D int64 array (rejects fractional values)."""
    arr = np.asarray(ts)
    if arr.ndim != 1:
        raise format_error(path, field, "a 1-D array of integer timestamps", f"shape {arr.shape}")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            raise format_error(path, field, "integer timestamps", "non-integer values")
    elif arr.dtype.kind not in "iu" and arr.size:
        raise format_error(path, field, "integer timestamps", f"dtype {arr.dtype}")
    return arr.astype(np.int64)


def as_poses(poses: ArrayLike, path: PathLike | None, field: str = "poses") -> F64:
    """Poses as a finite float64 (N, 4, 4) array with a [0 0 0 1] last row."""
    T = np.asarray(poses, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise format_error(path, field, "shape (N, 4, 4)", f"shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise format_error(path, field, "finite values", "NaN or infinity")
    if np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(initial=0.0) > 1e-12:
        raise format_error(path, field, "last row [0, 0, 0, 1]", "another last row")
    return T


def as_uint8(values: ArrayLike | None, shape: tuple[int, ...], path: PathLike | None,
             field: str) -> NDArray[np.uint8]:
    """Integer values in [0, 255] of the given shape as uint8 (zeros when ``values`` is None)."""
    if values is None:
        return np.zeros(shape, dtype=np.uint8)
    arr = np.asarray(values)
    if arr.shape != shape or (arr.size and not (arr.min() >= 0 and arr.max() <= 255)):
        raise format_error(path, field, f"{shape} values in [0, 255]", f"shape {arr.shape}")
    if arr.dtype.kind == "f" and np.any(arr != np.round(arr)):
        raise format_error(path, field, "integer values", "fractional values")
    return arr.astype(np.uint8)


def rotation_errors(R_n33: F64) -> F64:
    """Per rotation max(|R^T R - I|, |det R - 1|): zero for an exact rotation."""
    gram = np.einsum("nji,njk->nik", R_n33, R_n33) - np.eye(3)
    ortho = np.abs(gram).reshape(len(R_n33), -1).max(axis=1, initial=0.0)
    return np.maximum(ortho, np.abs(np.linalg.det(R_n33) - 1.0)) if len(R_n33) else ortho


def check_rotations(R_n33: F64, tol: float, path: PathLike | None, field: str) -> None:
    """Raise FormatError naming the first rotation that is not orthonormal within ``tol``."""
    err = rotation_errors(R_n33)
    bad = np.flatnonzero(~(err <= tol))
    if bad.size:
        i = int(bad[0])
        raise format_error(
            path, field, f"orthonormal rotations (tolerance {tol:g})",
            f"error {err[i]:.3g} at row {i} ({bad.size} bad rows)",
        )


def project_rotations(R_n33: F64) -> F64:
    """Nearest rotations (batched SVD with det = +1), as se3.project_to_so3 does for one."""
    U, _, Vt = np.linalg.svd(R_n33)
    sign = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[:, :, 2] *= sign[:, None]
    return U @ Vt


def euler_to_matrix_batch(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> F64:
    """Vectorised se3.euler_to_matrix: R = Rz(yaw) Ry(pitch) Rx(roll), shape (N, 3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    R = np.empty((np.size(cr), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R


def poses_from_xyzrpy(xyzrpy_n6: F64) -> F64:
    """(N, 6) rows x, y, z, roll, pitch, yaw -> (N, 4, 4) poses, R = Rz Ry Rx."""
    T = np.tile(np.eye(4), (len(xyzrpy_n6), 1, 1))
    T[:, :3, :3] = euler_to_matrix_batch(xyzrpy_n6[:, 3], xyzrpy_n6[:, 4], xyzrpy_n6[:, 5])
    T[:, :3, 3] = xyzrpy_n6[:, :3]
    return T


def xyzrpy_from_poses(T_n44: F64) -> F64:
    """Vectorised se3.xyzrpy_from_pose: (N, 4, 4) -> (N, 6), same formulas."""
    from leader.geometry import se3

    R = T_n44[:, :3, :3]
    out = np.empty((len(T_n44), 6))
    out[:, :3] = T_n44[:, :3, 3]
    cos_pitch = np.hypot(R[:, 2, 1], R[:, 2, 2])
    out[:, 4] = np.arctan2(-R[:, 2, 0], cos_pitch)
    roll = np.where(cos_pitch > se3.GIMBAL_LOCK_COS, np.arctan2(R[:, 2, 1], R[:, 2, 2]), 0.0)
    sr, cr = np.sin(roll), np.cos(roll)
    out[:, 3] = roll
    out[:, 5] = np.arctan2(sr * R[:, 0, 2] - cr * R[:, 0, 1], cr * R[:, 1, 1] - sr * R[:, 1, 2])
    return out


def format_rows(first_col: NDArray, values_nk: F64, sep: str = ",") -> str:
    """Text lines "<int><sep><repr floats...>" (repr: the shortest exact float64 strings)."""
    return "".join(
        sep.join([str(t), *map(repr, row)]) + "\n"
        for t, row in zip(first_col.tolist(), values_nk.tolist(), strict=True)
    )


def load_numeric_csv(
    path: PathLike, columns: tuple[str, ...], usecols: tuple[int, ...], *, skiprows: int = 0
) -> F64:
    """Numeric columns of a comma-separated file as float64 (n_rows, len(usecols)).

    Uses numpy's C parser; on failure scans the lines to name the first bad line and field.
    ``columns`` names every column of a row (its length is the expected column count).
    """
    try:
        with warnings.catch_warnings():  # an empty file is an empty table, not a warning
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", usecols=usecols, skiprows=skiprows, ndmin=2,
                              dtype=np.float64, encoding="utf-8")
    except ValueError as exc:
        _raise_first_bad_line(path, columns, usecols, skiprows)
        raise format_error(path, "rows", "numeric CSV rows", str(exc)) from exc
    if data.size == 0:
        return np.empty((0, len(usecols)))
    _check_column_count(path, len(columns), skiprows)
    return data


def _check_column_count(path: PathLike, n_columns: int, skiprows: int) -> None:
    """numpy ignores surplus columns when usecols is given; reject rows with another count."""
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if number > skiprows and line.strip() and line.count(",") != n_columns - 1:
                raise format_error(path, f"line {number}", f"{n_columns} comma-separated fields",
                                   f"{line.count(',') + 1} fields")


def _raise_first_bad_line(
    path: PathLike, columns: tuple[str, ...], usecols: tuple[int, ...], skiprows: int
) -> None:
    with open(path, encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if number <= skiprows or not line.strip():
                continue
            fields = line.rstrip("\r\n").split(",")
            if len(fields) != len(columns):
                raise format_error(path, f"line {number}", f"{len(columns)} comma-separated "
                                   "fields", f"{len(fields)} fields")
            for col in usecols:
                try:
                    float(fields[col])
                except ValueError:
                    raise format_error(path, f"line {number} column '{columns[col]}'", "a number",
                                       repr(fields[col])) from None


_TIMESTAMP_NAME = re.compile(r"^(\d+)$")


def list_timestamped_files(directory: PathLike, suffix: str) -> tuple[I64, list[Path]]:
    """Files named ``<integer timestamp><suffix>`` in ``directory``, sorted by timestamp.

    Other names (temporary files of interrupted atomic writes among them) are ignored.
    """
    found: list[tuple[int, Path]] = []
    for entry in Path(directory).iterdir():
        if entry.name.endswith(suffix):
            match = _TIMESTAMP_NAME.match(entry.name[: len(entry.name) - len(suffix)])
            if match:
                found.append((int(match.group(1)), entry))
    found.sort()
    return np.array([t for t, _ in found], dtype=np.int64), [p for _, p in found]
