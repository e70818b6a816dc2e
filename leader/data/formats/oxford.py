"""Oxford Radar RobotCar formats: Velodyne .bin and raw .png scans, timestamps, INS, extrinsics.

Layout of a dataset root (sequence directories carry the suffix ``-radar-oxford-10k``)::

    <root>/<seq>-radar-oxford-10k/velodyne_left/<ts>.bin   float32 PLANAR 4xN: x.., y.., z.., r..
    <root>/<seq>-radar-oxford-10k/velodyne_left/<ts>.png   raw scan image (below)
    <root>/<seq>-radar-oxford-10k/velodyne_left.timestamps "<microseconds> <chunk>" per line
    <root>/<seq>-radar-oxford-10k/gps/ins.csv              INS poses, header row, 15 columns
    <root>/extrinsics/<sensor>.txt                         "x y z roll pitch yaw" (m, rad)

Raw .png: an 8-bit grayscale image of 106 rows and one column per azimuth firing. Rows 0-31 are
the intensities of the 32 lasers, rows 32-95 their ranges as little-endian uint16 byte pairs
(metres = value * 0.002), rows 96-97 the azimuth as uint16 in 0.01 degrees, rows 98-105 an
int64 timestamp per column.

Row order of the lasers (our decision, documented): the public SDK assigns its 32 angles to the
rows in sorted order, -10.67 deg for row 0 up to +30.67 deg for row 31, with the point model
x = sin(a) r cos(e), y = -cos(a) r cos(e), z = r sin(e) - 0.090805. The Oxford sensor frame is
z-down (its extrinsics are in the z-down vehicle frame), so those angles are depressions: row 0
is the top laser (true elevation +10.67 deg) and row 31 the bottom one (-30.67 deg). We use the
exact HDL-32E angles (-92 + 4 k) / 3 deg rather than the SDK's 4-decimal radians (a difference
below 5e-5 rad), in that row order; :func:`png_ray_directions` is the single place that defines
it, for the reader and for the synthetic sensor alike.

Poses: INS rows give T_world_ins from (northing, easting, down, roll, pitch, yaw) in float64
(UTM northing ~5.7e6 m has a float32 spacing of 0.5 m: it never passes through float32 here).
Sensor pose = T_world_ins @ inv(T_ins) @ T_sensor, the extrinsics being relative to the same
vehicle (stereo camera) frame, R = Rz Ry Rx.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.data.formats import hdl32e, png, timeline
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
    list_timestamped_files,
    load_numeric_csv,
    poses_from_xyzrpy,
    xyzrpy_from_poses,
)
from leader.geometry import se3
from leader.io import atomic_write_bytes, atomic_write_text

SEQUENCE_SUFFIX = "-radar-oxford-10k"

# --- velodyne_left/<ts>.bin ---------------------------------------------------------------------


def read_velodyne_bin(path: PathLike) -> Scan:
    """Read a planar float32 4xN scan: (N, 3) float64 points and float32 reflectance."""
    size = Path(path).stat().st_size
    if size % 16:
        raise format_error(path, "file size", "a multiple of 16 bytes (planar float32 4xN: "
                           "x, y, z, reflectance rows)", f"{size} bytes")
    planar_4n = np.fromfile(path, dtype="<f4").reshape(4, -1)
    return Scan(planar_4n[:3].T.astype(np.float64), planar_4n[3].copy(), None)


def write_velodyne_bin(path: PathLike, points: ArrayLike, reflectance: ArrayLike) -> None:
    """Write a scan as planar little-endian float32 4xN (exact for float32 input)."""
    pts = np.asarray(points, dtype=np.float64)
    refl = np.asarray(reflectance, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or refl.shape != (len(pts),):
        raise format_error(path, "points/reflectance", "(N, 3) points and (N,) reflectance",
                           f"shapes {pts.shape} and {refl.shape}")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(refl))):
        raise format_error(path, "points/reflectance", "finite values", "NaN or infinity")
    planar_4n = np.empty((4, len(pts)), dtype="<f4")  # one conversion, no stacked copy
    planar_4n[:3] = pts.T
    planar_4n[3] = refl
    atomic_write_bytes(path, planar_4n.tobytes())


# --- velodyne_left/<ts>.png ---------------------------------------------------------------------

PNG_HEIGHT = 106
RANGE_SCALE_M = hdl32e.RANGE_RESOLUTION_M
MAX_PNG_RANGE_M = 65535 * RANGE_SCALE_M  # 131.07 m
AZIMUTH_UNITS_PER_TURN = 36000  # 0.01 degree
#: Angle e of each png row in the SDK's sign convention (z-down frame: positive = downwards).
PNG_ROW_ANGLES_RAD = np.deg2rad(-hdl32e.ELEVATIONS_DEG_SORTED[::-1])
PNG_ROW_ANGLES_RAD.setflags(write=False)
#: HDL-32E laser id (firing order) of each png row.
PNG_ROW_LASER_IDS = np.array(
    [int(np.argmin(np.abs(hdl32e.ELEVATIONS_DEG_BY_LASER_ID + np.rad2deg(e))))
     for e in PNG_ROW_ANGLES_RAD], dtype=np.uint8)


class RawScan(NamedTuple):
    """A decoded raw scan: ranges (32, C) m, intensities (32, C) uint8, azimuths (C,) rad,
    timestamps (C,) int64 microseconds."""

    ranges: F64
    intensities: NDArray[np.uint8]
    azimuths: F64
    timestamps: I64


def decode_velodyne_png(image_hw: NDArray[np.uint8], path: PathLike | None = None) -> RawScan:
    """Split a (106, C) raw image into its fields (see the module docstring)."""
    img = np.asarray(image_hw)
    if img.ndim != 2 or img.shape[0] != PNG_HEIGHT or img.dtype != np.uint8:
        raise format_error(path, "image", f"({PNG_HEIGHT}, C) uint8", f"{img.shape} {img.dtype}")
    by_column = np.ascontiguousarray(img.T)  # (C, 106): one firing's bytes are contiguous
    ranges = by_column[:, 32:96].view("<u2").T * RANGE_SCALE_M
    azimuths = by_column[:, 96:98].view("<u2")[:, 0] * (2.0 * np.pi / AZIMUTH_UNITS_PER_TURN)
    timestamps = by_column[:, 98:106].view("<i8")[:, 0].astype(np.int64)
    return RawScan(ranges, img[:32].copy(), azimuths, timestamps)


def encode_velodyne_png(
    ranges: ArrayLike,
    intensities: ArrayLike,
    azimuths: ArrayLike,
    timestamps: ArrayLike,
    path: PathLike | None = None,
) -> NDArray[np.uint8]:
    """(106, C) raw image from the fields; ranges rounded to 2 mm, azimuths to 0.01 deg.

    Ranges must be finite in [0, 131.07] m (0 = no return); azimuths are taken modulo 2 pi.
    """
    r = np.asarray(ranges, dtype=np.float64)
    cols = r.shape[1] if r.ndim == 2 else -1
    if r.shape != (hdl32e.N_LASERS, cols) or cols < 1 or not np.all(np.isfinite(r)):
        raise format_error(path, "ranges", "finite (32, C) metres, C >= 1", f"shape {r.shape}")
    if r.min() < 0 or r.max() > MAX_PNG_RANGE_M:
        raise format_error(path, "ranges", f"values in [0, {MAX_PNG_RANGE_M}] m",
                           f"[{r.min()}, {r.max()}]")
    inten = as_uint8(intensities, r.shape, path, "intensities")
    az = np.asarray(azimuths, dtype=np.float64)
    ts = as_timestamps(timestamps, path, "timestamps")
    if az.shape != (cols,) or ts.shape != (cols,) or not np.all(np.isfinite(az)):
        raise format_error(path, "azimuths/timestamps", f"finite ({cols},) arrays",
                           f"shapes {az.shape}, {ts.shape}")
    az_units = np.rint(az * (AZIMUTH_UNITS_PER_TURN / (2.0 * np.pi))) % AZIMUTH_UNITS_PER_TURN
    by_column = np.empty((cols, PNG_HEIGHT), dtype=np.uint8)
    by_column[:, :32] = inten.T
    by_column[:, 32:96] = np.ascontiguousarray(np.rint(r / RANGE_SCALE_M).astype("<u2").T).view(
        np.uint8)
    by_column[:, 96:98] = az_units.astype("<u2")[:, None].view(np.uint8)
    by_column[:, 98:106] = ts.astype("<i8")[:, None].view(np.uint8)
    return np.ascontiguousarray(by_column.T)


def read_velodyne_png(path: PathLike) -> RawScan:
    """Read a raw Velodyne png into ranges, intensities, azimuths and timestamps."""
    return decode_velodyne_png(png.decode_gray8(Path(path).read_bytes(), path), path)


def write_velodyne_png(
    path: PathLike,
    ranges: ArrayLike,
    intensities: ArrayLike,
    azimuths: ArrayLike,
    timestamps: ArrayLike,
) -> None:
    """Write a raw Velodyne png atomically; identical input gives byte-identical files."""
    image = encode_velodyne_png(ranges, intensities, azimuths, timestamps, path)
    atomic_write_bytes(path, png.encode_gray8(image))


def png_ray_directions(azimuths: ArrayLike, head_rate_hz: float = 0.0) -> F64:
    """Unit ray directions (32, C, 3) of the png rows in the Oxford (z-down) sensor frame.

    d = (sin(a) cos(e), -cos(a) cos(e), sin(e)); a point is r d + (0, 0, -0.090805).
    ``head_rate_hz`` 0 (the SDK): every laser of a column at the column's azimuth; a spin rate:
    each laser at the azimuth the head reached at its firing time (laser k fires k * 1.152 us
    after the column's first laser; the png angle grows with time).
    """
    turn_l = 2 * np.pi * head_rate_hz * hdl32e.FIRING_OFFSETS_S_BY_LASER_ID[PNG_ROW_LASER_IDS]
    a = np.asarray(azimuths, dtype=np.float64)[None, :] + turn_l[:, None]
    e = PNG_ROW_ANGLES_RAD[:, None]
    return np.stack([np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e),
                     np.broadcast_to(np.sin(e), a.shape)], axis=-1)


#: Origin of every ray: the firing centre sits above the base (z is down).
PNG_RAY_ORIGIN = np.array([0.0, 0.0, -hdl32e.BASE_TO_FIRE_HEIGHT_M])


def png_to_points(
    ranges: ArrayLike,
    intensities: ArrayLike,
    azimuths: ArrayLike,
    *,
    min_range: float = hdl32e.MIN_RANGE_M,
    head_rate_hz: float = 0.0,
) -> Scan:
    """Points of a raw scan where range > ``min_range``, row-major (row 0 first).

    ``head_rate_hz``: 0 places every laser at its column's azimuth (the SDK's conversion);
    the spin rate places each at its firing time's azimuth (see :func:`png_ray_directions`).

    Returns float64 points, uint8 intensities and the HDL-32E laser id of each point's row.
    """
    r = np.asarray(ranges, dtype=np.float64)
    cols = np.shape(azimuths)
    if r.shape != (hdl32e.N_LASERS, *cols) or np.shape(intensities) != r.shape:
        raise format_error(None, "ranges/intensities",
                           f"shape (32, C), C = {np.size(azimuths)} azimuths",
                           f"{r.shape} and {np.shape(intensities)}")
    valid = r > min_range
    dirs = png_ray_directions(azimuths, head_rate_hz)[valid]
    pts = PNG_RAY_ORIGIN + r[valid][:, None] * dirs
    rows = np.broadcast_to(PNG_ROW_LASER_IDS[:, None], r.shape)[valid]
    return Scan(pts, np.asarray(intensities, dtype=np.uint8)[valid], rows.copy())


def read_png_scan(path: PathLike) -> Scan:
    """Points of a raw png scan (the SDK's conversion, in the z-down sensor frame)."""
    raw = read_velodyne_png(path)
    return png_to_points(raw.ranges, raw.intensities, raw.azimuths)


# --- <sensor>.timestamps ------------------------------------------------------------------------


def read_timestamps(path: PathLike) -> tuple[I64, I64]:
    """``<microseconds> <chunk>`` lines -> (timestamps, chunks), strictly increasing."""
    try:
        with warnings.catch_warnings():  # an empty file is an empty list, not a warning
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, dtype=np.int64, ndmin=2, encoding="utf-8")
    except ValueError as exc:
        raise format_error(path, "lines", "'<microseconds> <chunk>' integers", str(exc)) from exc
    if data.size and data.shape[1] != 2:
        raise format_error(path, "columns", "2 (timestamp, chunk)", data.shape[1])
    data = data.reshape(-1, 2)
    check_strictly_increasing(data[:, 0], path, "timestamps")
    return data[:, 0].copy(), data[:, 1].copy()


def write_timestamps(
    path: PathLike, timestamps: ArrayLike, chunks: ArrayLike | None = None
) -> None:
    """Write a .timestamps file (chunk 1 everywhere unless given)."""
    ts = as_timestamps(timestamps, path, "timestamps")
    check_strictly_increasing(ts, path, "timestamps")
    ch = np.ones_like(ts) if chunks is None else as_timestamps(chunks, path, "chunks")
    if ch.shape != ts.shape:
        raise format_error(path, "chunks", f"{ts.shape} values", ch.shape)
    atomic_write_text(path, "".join(f"{int(t)} {int(c)}\n" for t, c in zip(ts, ch, strict=True)))


# --- gps/ins.csv --------------------------------------------------------------------------------

INS_COLUMNS = (
    "timestamp", "ins_status", "latitude", "longitude", "altitude", "northing", "easting", "down",
    "utm_zone", "velocity_north", "velocity_east", "velocity_down", "roll", "pitch", "yaw",
)
_INS_POSE_COLUMNS = (0, 5, 6, 7, 12, 13, 14)  # timestamp, northing, easting, down, r, p, y


class InsTrack(NamedTuple):
    """INS poses T_world_ins (float64, absolute UTM) and the status string of every row."""

    timestamps: I64
    poses: F64
    status: tuple[str, ...]


def read_ins_csv(path: PathLike) -> InsTrack:
    """Read gps/ins.csv (header row, the 15 columns of :data:`INS_COLUMNS`) in float64."""
    with open(path, encoding="utf-8") as handle:
        header = tuple(h.strip() for h in handle.readline().rstrip("\r\n").split(","))
    if header != INS_COLUMNS:
        raise format_error(path, "header", ",".join(INS_COLUMNS), ",".join(header))
    data = load_numeric_csv(path, INS_COLUMNS, _INS_POSE_COLUMNS, skiprows=1)
    status = _read_status_column(path) if len(data) else np.empty(0, dtype=str)
    ts = as_timestamps(data[:, 0], path, "column 'timestamp'")
    check_strictly_increasing(ts, path, "column 'timestamp'")
    if not np.all(np.isfinite(data[:, 1:])):
        raise format_error(path, "pose columns", "finite values", "NaN or infinity")
    return InsTrack(ts, poses_from_xyzrpy(data[:, 1:]), tuple(str(s) for s in status))


def _read_status_column(path: PathLike) -> NDArray[np.str_]:
    return np.loadtxt(path, dtype=str, delimiter=",", usecols=(1,), skiprows=1, ndmin=1,
                      encoding="utf-8")


def write_ins_csv(
    path: PathLike,
    timestamps: ArrayLike,
    poses: ArrayLike,
    *,
    status: str = "INS_SOLUTION_GOOD",
    utm_zone: str = "30U",
    extra: dict[str, ArrayLike] | None = None,
) -> None:
    """Write INS poses as gps/ins.csv with repr precision (exact float64 round trip).

    ``extra`` fills latitude, longitude, altitude and the velocities (default 0: they are not
    derived from the poses).
    """
    ts = as_timestamps(timestamps, path, "timestamps")
    T = as_poses(poses, path)
    if len(ts) != len(T):
        raise format_error(path, "timestamps", f"{len(T)} timestamps (one per pose)", len(ts))
    check_strictly_increasing(ts, path, "timestamps")
    fill = {name: np.zeros(len(ts)) for name in INS_COLUMNS[2:5] + INS_COLUMNS[9:12]}
    for name, values in (extra or {}).items():
        if name not in fill or np.shape(values) != (len(ts),):
            raise format_error(path, f"extra[{name!r}]", f"one of {sorted(fill)} with {len(ts)} "
                               "values", np.shape(values))
        fill[name] = np.asarray(values, dtype=np.float64)
    xyzrpy = xyzrpy_from_poses(T)
    before = np.column_stack([*(fill[c] for c in INS_COLUMNS[2:5]), xyzrpy[:, :3]])  # ..down
    after = np.column_stack([*(fill[c] for c in INS_COLUMNS[9:12]), xyzrpy[:, 3:]])  # vel..yaw
    lines = [",".join(INS_COLUMNS)]
    for t, b, a in zip(ts.tolist(), before.tolist(), after.tolist(), strict=True):
        lines.append(",".join([str(t), status, *map(repr, b), utm_zone, *map(repr, a)]))
    atomic_write_text(path, "\n".join(lines) + "\n")


# --- extrinsics and sensor poses ----------------------------------------------------------------

#: Published extrinsics (x, y, z m; roll, pitch, yaw rad), relative to the vehicle frame.
EXTRINSICS_XYZRPY: dict[str, tuple[float, ...]] = {
    "velodyne_left": (-0.60072, -0.34077, -0.26837, -0.0053948, -0.041998, -3.1337),
    "velodyne_right": (-0.61153, 0.55676, -0.27023, 0.0027052, -0.041999, -3.1357),
    "ins": (-1.7132, 0.1181, 1.1948, -0.0125, 0.0400, 0.0050),
}


def extrinsic_pose(name: str) -> F64:
    """T_vehicle_sensor of a published extrinsic: velodyne_left, velodyne_right or ins."""
    if name not in EXTRINSICS_XYZRPY:
        raise format_error(None, "extrinsic", f"one of {sorted(EXTRINSICS_XYZRPY)}", repr(name))
    return se3.pose_from_xyzrpy(*EXTRINSICS_XYZRPY[name])


def read_extrinsics(path: PathLike) -> F64:
    """Read an extrinsics file (one line: x y z roll pitch yaw) as a 4x4 pose."""
    lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if ln.strip()]
    try:
        values = [float(v) for v in lines[0].replace(",", " ").split()] if len(lines) == 1 else []
    except ValueError as exc:
        raise format_error(path, "line 1", "six numbers x y z roll pitch yaw", str(exc)) from exc
    if len(values) != 6 or not np.all(np.isfinite(values)):
        raise format_error(path, "contents", "one line of six finite numbers x y z roll pitch "
                           "yaw", f"{len(lines)} lines, {len(values)} values")
    return se3.pose_from_xyzrpy(*values)


def write_extrinsics(path: PathLike, xyzrpy: ArrayLike) -> None:
    """Write an extrinsics file (one line of six numbers, repr precision)."""
    values = np.asarray(xyzrpy, dtype=np.float64)
    if values.shape != (6,) or not np.all(np.isfinite(values)):
        raise format_error(path, "xyzrpy", "six finite numbers", values.shape)
    atomic_write_text(path, " ".join(repr(float(v)) for v in values) + "\n")


def sensor_poses_from_ins(
    ins_poses: ArrayLike,
    sensor: str = "velodyne_left",
    *,
    T_ins: ArrayLike | None = None,
    T_sensor: ArrayLike | None = None,
) -> F64:
    """T_world_sensor = T_world_ins @ inv(T_ins) @ T_sensor for (N, 4, 4) INS poses.

    The extrinsics default to the published values; pass them to use ones read from files.
    """
    T_i = extrinsic_pose("ins") if T_ins is None else np.asarray(T_ins, dtype=np.float64)
    T_s = extrinsic_pose(sensor) if T_sensor is None else np.asarray(T_sensor, dtype=np.float64)
    return as_poses(ins_poses, None, "ins poses") @ (se3.invert(T_i) @ T_s)


def sensor_poses_at(
    ins: InsTrack,
    sensor_ts: ArrayLike,
    sensor: str = "velodyne_left",
    *,
    max_gap_us: int | None = None,
    T_ins: ArrayLike | None = None,
    T_sensor: ArrayLike | None = None,
) -> F64:
    """Sensor poses at ``sensor_ts``: INS poses interpolated (SLERP + linear), then extrinsics."""
    T_world_ins = timeline.interpolate_poses(ins.timestamps, ins.poses, sensor_ts,
                                             max_gap=max_gap_us)
    return sensor_poses_from_ins(T_world_ins, sensor, T_ins=T_ins, T_sensor=T_sensor)


# --- paths --------------------------------------------------------------------------------------


def sequence_dir(root: PathLike, sequence: str, suffix: str = SEQUENCE_SUFFIX) -> Path:
    """``<root>/<sequence><suffix>`` (the suffix is not repeated when already present)."""
    name = sequence if sequence.endswith(suffix) else sequence + suffix
    return Path(root) / name


def velodyne_dir(root: PathLike, sequence: str, sensor: str = "velodyne_left") -> Path:
    return sequence_dir(root, sequence) / sensor


def velodyne_scan_path(
    root: PathLike, sequence: str, timestamp: int, *, sensor: str = "velodyne_left",
    ext: str = ".bin",
) -> Path:
    return velodyne_dir(root, sequence, sensor) / f"{int(timestamp)}{ext}"


def timestamps_path(root: PathLike, sequence: str, sensor: str = "velodyne_left") -> Path:
    return sequence_dir(root, sequence) / f"{sensor}.timestamps"


def ins_path(root: PathLike, sequence: str) -> Path:
    return sequence_dir(root, sequence) / "gps" / "ins.csv"


def extrinsics_path(root: PathLike, name: str) -> Path:
    return Path(root) / "extrinsics" / f"{name}.txt"


def list_velodyne_scans(
    root: PathLike, sequence: str, *, sensor: str = "velodyne_left", ext: str = ".bin"
) -> tuple[I64, list[Path]]:
    """Timestamps and paths of a sequence's scans, sorted by time."""
    directory = velodyne_dir(root, sequence, sensor)
    if not directory.is_dir():
        raise format_error(directory, "directory", "an existing scan directory", "missing")
    return list_timestamped_files(directory, ext)
