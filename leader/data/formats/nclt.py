"""NCLT raw formats: velodyne_sync scans, velodyne_hits packets, groundtruth CSV, paths.

Layout of a dataset root::

    <root>/<date>/velodyne_sync/<utime>.bin     one scan, 8-byte records, no header
    <root>/<date>/velodyne_hits.bin             the raw packet stream
    <root>/<date>/groundtruth_<date>.csv        body poses at ~100 Hz

A record is x, y, z as little-endian UNSIGNED uint16, then uint8 intensity and uint8 laser id;
metres = raw * 0.005 - 100, so [-100, 227.675] m is representable. Reading the coordinates as
signed int16 (as two public loaders do) turns every value >= +63.84 m into value - 327.68 m.

Frames: scan points are in the Velodyne frame with z DOWN (x forward, y right): the devkit's
viewer plots -z and KISS-ICP flips y and z of every scan to get z up, and the Velodyne's
body extrinsic below has a roll of 0.8 deg in the z-down body frame. Specs say so with
``[rectification] sensor_up = "-z"``, which the ground rectification turns up first.

Ground-truth poses are body poses (NED-like, z down), R = Rz(heading) Ry(pitch) Rx(roll). The
relocalization references pair every scan with the nearest ground-truth row and apply no
body->Velodyne extrinsic; :data:`BODY_TO_VELODYNE_XYZRPY` is provided but applied nowhere by
default (see :func:`body_to_velodyne`).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from leader.data.formats import timeline
from leader.data.formats.base import (
    F64,
    I64,
    PathLike,
    Scan,
    as_poses,
    as_timestamps,
    as_uint8,
    check_strictly_increasing,
    format_error,
    format_rows,
    list_timestamped_files,
    load_numeric_csv,
    poses_from_xyzrpy,
    xyzrpy_from_poses,
)
from leader.errors import FormatError
from leader.geometry import se3
from leader.io import atomic_open, atomic_write_bytes

#: One point record of velodyne_sync/*.bin and velodyne_hits.bin (8 bytes, little-endian).
RECORD_DTYPE = np.dtype(
    [("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("intensity", "u1"), ("laser_id", "u1")]
)
SCALE_M = 0.005
OFFSET_M = -100.0
MIN_COORD_M = OFFSET_M
MAX_COORD_M = 65535 * SCALE_M + OFFSET_M  # 227.675 m

#: Body -> Velodyne extrinsic (x, y, z in m; roll, pitch, yaw in rad) from the NCLT release.
BODY_TO_VELODYNE_XYZRPY = (
    0.002, -0.004, -0.957, *np.deg2rad([0.807, 0.166, -90.703]).tolist()
)

HITS_MAGIC = 44444
HITS_HEADER = struct.Struct("<4HIQ4x")  # 4 x magic, hit count, utime, 4 padding bytes: 24 bytes

GROUNDTRUTH_COLUMNS = ("utime", "x", "y", "z", "roll", "pitch", "heading")


def body_to_velodyne() -> F64:
    """T_body_velodyne (4x4). Not applied by the readers: the references use body poses."""
    return se3.pose_from_xyzrpy(*BODY_TO_VELODYNE_XYZRPY)


# --- point records --------------------------------------------------------------------------


def decode_records(records: np.ndarray) -> Scan:
    """Structured records (RECORD_DTYPE) -> Scan with float64 metres."""
    xyz_raw = np.stack([records["x"], records["y"], records["z"]], axis=1)
    points = xyz_raw.astype(np.float64) * SCALE_M + OFFSET_M
    return Scan(points, records["intensity"].copy(), records["laser_id"].copy())


def encode_records(
    points: ArrayLike,
    intensity: ArrayLike | None = None,
    laser_id: ArrayLike | None = None,
    *,
    clip: bool = False,
    path: PathLike | None = None,
) -> np.ndarray:
    """Quantise points to 5 mm (round to nearest) into RECORD_DTYPE records.

    Coordinates that do not round into [-100, 227.675] m raise FormatError, or are clipped to
    that interval when ``clip`` is True. Intensity and laser id default to 0 and must fit in uint8.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise format_error(path, "points", "(N, 3) metres", f"shape {pts.shape}")
    # in place: the same operations as np.rint((pts - OFFSET_M) / SCALE_M), without the fresh
    # temporaries whose page faults cost ~10x the arithmetic on a large scan
    raw = pts - OFFSET_M
    raw /= SCALE_M
    np.rint(raw, out=raw)
    lo, hi = float(raw.min(initial=0.0)), float(raw.max(initial=0.0))  # NaN propagates
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise format_error(path, "points", "finite values", "NaN or infinity")
    if clip:
        np.clip(raw, 0, 65535, out=raw)
    elif lo < 0 or hi > 65535:
        bad = pts[np.any((raw < 0) | (raw > 65535), axis=1)][0]
        raise format_error(path, "points", f"coordinates in [{MIN_COORD_M}, {MAX_COORD_M}] m "
                           "(pass clip=True to clip)", f"point {bad.tolist()}")
    records = np.empty(len(pts), dtype=RECORD_DTYPE)
    # x, y, z are the first three little-endian uint16 words of each 8-byte record
    np.copyto(records.view("<u2").reshape(-1, 4)[:, :3], raw, casting="unsafe")
    records["intensity"] = as_uint8(intensity, (len(pts),), path, "intensity")
    records["laser_id"] = as_uint8(laser_id, (len(pts),), path, "laser_id")
    return records


# --- velodyne_sync/<utime>.bin ----------------------------------------------------------------


def read_velodyne_sync(path: PathLike) -> Scan:
    """Read one velodyne_sync scan with a single np.fromfile of the unsigned record dtype."""
    size = Path(path).stat().st_size
    if size % RECORD_DTYPE.itemsize:
        raise format_error(path, "file size", f"a multiple of {RECORD_DTYPE.itemsize} bytes "
                           "(x, y, z uint16, intensity, laser id uint8)", f"{size} bytes")
    return decode_records(np.fromfile(path, dtype=RECORD_DTYPE))


def write_velodyne_sync(
    path: PathLike,
    points: ArrayLike,
    intensity: ArrayLike | None = None,
    laser_id: ArrayLike | None = None,
    *,
    clip: bool = False,
) -> None:
    """Write one scan atomically, quantised to 5 mm (see :func:`encode_records`)."""
    records = encode_records(points, intensity, laser_id, clip=clip, path=path)
    atomic_write_bytes(path, records.tobytes())


# --- velodyne_hits.bin -------------------------------------------------------------------------


class HitsPacket(NamedTuple):
    """One packet of velodyne_hits.bin: its utime and its hits."""

    utime: int
    scan: Scan


def iter_velodyne_hits(path: PathLike) -> Iterator[HitsPacket]:
    """Iterate over the packets of a velodyne_hits.bin file, streaming from disk."""
    with open(path, "rb") as handle:
        offset = 0
        while header := handle.read(HITS_HEADER.size):
            if len(header) < HITS_HEADER.size:
                raise format_error(path, f"packet header at byte {offset}",
                                   f"{HITS_HEADER.size} bytes", f"{len(header)} bytes")
            *magic, n_hits, utime = HITS_HEADER.unpack(header)
            if any(m != HITS_MAGIC for m in magic):
                raise format_error(path, f"packet magic at byte {offset}",
                                   f"four uint16 = {HITS_MAGIC}", magic)
            body = handle.read(n_hits * RECORD_DTYPE.itemsize)
            if len(body) != n_hits * RECORD_DTYPE.itemsize:
                raise format_error(path, f"hits of the packet at byte {offset}",
                                   f"{n_hits} records", f"{len(body)} bytes")
            offset += HITS_HEADER.size + len(body)
            yield HitsPacket(int(utime), decode_records(np.frombuffer(body, RECORD_DTYPE)))


def write_velodyne_hits(
    path: PathLike, packets: Iterable[HitsPacket], *, clip: bool = False
) -> int:
    """Write packets atomically (streaming); returns the number of packets written."""
    count = 0
    with atomic_open(path, "wb") as handle:
        for utime, scan in packets:
            records = encode_records(scan.points, scan.intensity, scan.laser_id, clip=clip,
                                     path=path)
            handle.write(HITS_HEADER.pack(*(HITS_MAGIC,) * 4, len(records), int(utime)))
            handle.write(records.tobytes())
            count += 1
    return count


# --- groundtruth_<date>.csv --------------------------------------------------------------------


class GroundTruthCsv(NamedTuple):
    """Poses of a groundtruth CSV and how many rows with NaN were dropped."""

    utimes: I64
    poses: F64
    n_nan_rows: int


def read_groundtruth_csv(path: PathLike, *, drop_nan: bool = True) -> GroundTruthCsv:
    """Read utime, x, y, z, roll, pitch, heading rows (no header) into (N, 4, 4) body poses.

    Rows with a NaN pose value are dropped (counted in ``n_nan_rows``) unless ``drop_nan`` is
    False, in which case they raise FormatError. Utimes must be integers, strictly increasing.
    """
    data = load_numeric_csv(path, GROUNDTRUTH_COLUMNS, tuple(range(7)))
    utimes = as_timestamps(data[:, 0], path, "column 'utime'")
    finite = np.all(np.isfinite(data[:, 1:]), axis=1)
    n_nan = int(np.count_nonzero(~finite))
    if n_nan and not drop_nan:
        raise format_error(path, f"line {int(np.argmin(finite)) + 1}", "finite pose values",
                           "NaN")
    utimes, data = utimes[finite], data[finite]
    check_strictly_increasing(utimes, path, "column 'utime'")
    return GroundTruthCsv(utimes, poses_from_xyzrpy(data[:, 1:]), n_nan)


def write_groundtruth_csv(path: PathLike, utimes: ArrayLike, poses: ArrayLike) -> None:
    """Write poses as NCLT groundtruth rows with repr precision (exact float64 round trip)."""
    ts = as_timestamps(utimes, path, "utimes")
    T = as_poses(poses, path)
    if len(ts) != len(T):
        raise format_error(path, "utimes", f"{len(T)} timestamps (one per pose)", len(ts))
    check_strictly_increasing(ts, path, "utimes")
    with atomic_open(path, "w") as handle:
        handle.write(format_rows(ts, xyzrpy_from_poses(T)))


# --- paths and pairing ------------------------------------------------------------------------


def sequence_dir(root: PathLike, date: str) -> Path:
    return Path(root) / date


def sync_dir(root: PathLike, date: str) -> Path:
    return sequence_dir(root, date) / "velodyne_sync"


def sync_scan_path(root: PathLike, date: str, utime: int) -> Path:
    return sync_dir(root, date) / f"{int(utime)}.bin"


def hits_path(root: PathLike, date: str) -> Path:
    return sequence_dir(root, date) / "velodyne_hits.bin"


def groundtruth_csv_path(root: PathLike, date: str) -> Path:
    return sequence_dir(root, date) / f"groundtruth_{date}.csv"


def list_sync_scans(root: PathLike, date: str) -> tuple[I64, list[Path]]:
    """Utimes and paths of the velodyne_sync scans of a sequence, sorted by time."""
    directory = sync_dir(root, date)
    if not directory.is_dir():
        raise FormatError(f"{directory}: velodyne_sync directory not found")
    return list_timestamped_files(directory, ".bin")


def scan_poses(
    gt_utimes: ArrayLike,
    gt_poses: ArrayLike,
    scan_utimes: ArrayLike,
    *,
    method: Literal["nearest", "interpolate"] = "nearest",
    max_dt_us: int | None = None,
) -> F64:
    """Ground-truth pose of every scan: the nearest row (the references' choice) or SLERP.

    ``max_dt_us`` bounds the distance to the nearest row ("nearest") or the gap between the two
    bracketing rows ("interpolate"), so scans in the holes left by NaN rows are reported.
    """
    if method == "nearest":
        return timeline.nearest_poses(gt_utimes, gt_poses, scan_utimes, max_dt=max_dt_us)[0]
    if method == "interpolate":
        return timeline.interpolate_poses(gt_utimes, gt_poses, scan_utimes, max_gap=max_dt_us)
    raise format_error(None, "method", "'nearest' or 'interpolate'", repr(method))
