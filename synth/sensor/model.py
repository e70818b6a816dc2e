"""A spinning multi-beam LiDAR (Velodyne HDL-32E by default) scanning a ray-cast scene.

The beam geometry is data: ``synth/sensor/beams/<name>.json`` lists the elevation of every laser by
laser id (= firing order), the firing interval, columns per revolution, rate and range limits.
A 16- or 64-beam sensor is a new table file (``vlp16.json`` is included), no code change.

One scan (:meth:`SensorModel.scan`):

1. Column j (of C) fires at t0 + j / (C * rate); laser k of the column fires
   ``k * firing_interval`` later (``time_offset_n`` reports this time). The column's azimuth
   (that of its first laser, the one a packet block or a png column records) is
   ``start_azimuth - 2 pi j / C`` for a clockwise sensor (``+`` for counter-clockwise), in the
   sensor frame (x forward, y left, z up; azimuth counter-clockwise from +x). The head keeps
   turning while the lasers fire: laser k is cast at the azimuth reached at its own firing
   time, ``2 pi rate * firing_offset_k`` further on (0.13 deg for the last HDL-32E laser at
   10 Hz), so a decoder that places each laser at the azimuth of its firing time, interpolated
   between block azimuths, reconstructs the points exactly.
2. The sensor pose of column j comes from ``pose_at``: a fixed 4x4 pose (no motion), a pair
   (T_start, T_end) interpolated over the revolution, or a callable t -> T_44 sampled at
   ``pose_knots`` times and interpolated in between (SLERP + linear; 0 = call it per column).
   The pose is evaluated per column (the 37 us spread of one column is below 1 mm at 20 m/s).
3. Rays are cast into the scene; hits beyond [min_range, max_range] (true range) are misses.
4. Range noise: Gaussian, sigma ``range_noise_sigma``, along the ray.
5. Return strength s = reflectivity * |cos(incidence)| * g(r), with the range falloff
   g(r) = 1 / (1 + (r / falloff_range)^2) (about 1 close by, 1/r^2 far away).
   Intensity = clip(round(255 * intensity_gain * s + e), 0, 255) as uint8, with e a uniform
   dither of standard deviation ``intensity_noise`` (counts).
6. Ray drop: p = drop_probability + (1 - drop_probability) * low_return_drop *
   clip(1 - s / low_return_threshold, 0, 1): weak returns (dark, far, grazing) drop more.

Points are raw, as NCLT and Oxford deliver them (not motion compensated): each point is in the
sensor frame at its own column's firing time, ``points_n3 = beam_origin + range * d_local``.
The scan as a whole is labelled with the pose at its reference time ``t_ref``
(``reference="start"``: t0, the first column; ``"end"``: t0 + one revolution).
With motion, ``T_ref @ points`` differs from the true world points by the motion during the
revolution; :meth:`Scan.deskewed_points` gives the motion-compensated points for comparison.

Everything random (drop, noise, dither) draws from the ``rng`` given to ``scan``: the same
generator state gives the same scan.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.errors import ConfigError
from leader.geometry.se3 import interpolate_poses_between, invert, relative_rotvecs
from synth.sensor.kernels import column_directions_kernel, returns_kernel
from synth.sensor.raycast import RaycastBackend, RayHits
from synth.world.scene import Scene

F64 = NDArray[np.float64]
BEAM_DIR = Path(__file__).resolve().parent / "beams"
PoseSource = np.ndarray | tuple[np.ndarray, np.ndarray] | Callable[[float], np.ndarray]


# ----------------------------------------------------------------------------- beam table


@dataclass(frozen=True)
class BeamTable:
    """Laser geometry and timing of a spinning LiDAR, indexed by laser id.

    JSON fields: ``elevation_deg`` (list, by laser id = firing order), ``firing_interval_us``
    (or a per-laser ``firing_offset_us`` list), ``columns_per_revolution``, ``rate_hz``,
    ``min_range_m``, ``max_range_m``; optional ``name``, ``range_accuracy_m``,
    ``range_resolution_m``, ``rotation`` ("cw" default, seen from above), ``comment``.
    """

    name: str
    elevation_deg_l: F64
    firing_offset_s_l: F64
    columns: int
    rate_hz: float
    min_range: float
    max_range: float
    range_accuracy: float
    range_resolution: float
    rotation: str  # "cw" | "ccw" seen from above

    @property
    def n_lasers(self) -> int:
        return len(self.elevation_deg_l)

    @classmethod
    def load(cls, name_or_path: str | Path) -> BeamTable:
        """Load ``synth/sensor/beams/<name>.json`` (e.g. "hdl32e", "vlp16") or a JSON file path."""
        path = Path(name_or_path)
        if not path.suffix:
            path = BEAM_DIR / f"{name_or_path}.json"
        if not path.is_file():
            raise ConfigError(f"beam table {path}: file not found (tables in {BEAM_DIR})")
        data = json.loads(path.read_text())
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, data: dict, source: str = "<dict>") -> BeamTable:
        def need(key: str) -> object:
            if key not in data:
                raise ConfigError(f"beam table {source}: missing field {key!r}")
            return data[key]

        elev = np.asarray(need("elevation_deg"), dtype=np.float64)
        if elev.ndim != 1 or len(elev) == 0 or np.any(np.abs(elev) >= 90):
            raise ConfigError(f"beam table {source}: field 'elevation_deg' must be a list of "
                              "angles in (-90, 90) degrees")
        if "firing_offset_us" in data:
            firing = np.asarray(data["firing_offset_us"], dtype=np.float64) * 1e-6
        else:
            firing = np.arange(len(elev)) * float(need("firing_interval_us")) * 1e-6
        if firing.shape != elev.shape:
            raise ConfigError(f"beam table {source}: 'firing_offset_us' needs one value per laser")
        rotation = str(data.get("rotation", "cw"))
        if rotation not in ("cw", "ccw"):
            raise ConfigError(f"beam table {source}: 'rotation' must be 'cw' or 'ccw'")
        return cls(str(data.get("name", source)), elev, firing,
                   int(need("columns_per_revolution")), float(need("rate_hz")),
                   float(need("min_range_m")), float(need("max_range_m")),
                   float(data.get("range_accuracy_m", 0.02)),
                   float(data.get("range_resolution_m", 0.0)), rotation)


# ----------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class SensorParams:
    """Noise, drop, intensity and timing parameters; ``None`` takes the beam table's value."""

    columns: int | None = None
    rate_hz: float | None = None
    min_range: float | None = None
    max_range: float | None = None
    range_noise_sigma: float = 0.02
    drop_probability: float = 0.01
    low_return_drop: float = 0.5
    low_return_threshold: float = 0.02
    intensity_gain: float = 1.0
    falloff_range: float = 35.0
    intensity_noise: float = 1.5
    start_azimuth_deg: float = 180.0  # first column looks backwards: the seam is behind
    reference: str = "start"  # "start" | "end": which time labels the scan
    pose_knots: int = 32  # samples of a callable pose_at per revolution; 0 = every column
    beam_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # in the sensor frame

    def __post_init__(self) -> None:
        if self.reference not in ("start", "end"):
            raise ConfigError(f"SensorParams.reference: expected 'start' or 'end', got "
                              f"{self.reference!r}")
        for name in ("drop_probability", "low_return_drop"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"SensorParams.{name}: expected in [0, 1]")
        if self.range_noise_sigma < 0 or self.intensity_noise < 0:
            raise ConfigError("SensorParams: noise levels must be >= 0")
        if self.pose_knots == 1 or self.pose_knots < 0:
            raise ConfigError("SensorParams.pose_knots: expected 0 or >= 2")


# ----------------------------------------------------------------------------- scan result


@dataclass
class Scan:
    """Returns of one revolution (N points) plus what is needed to reproduce them.

    Per point: ``points_n3`` (raw sensor-frame coordinates with noise), ``intensity_n``
    (uint8), ``laser_id_n`` (uint8), ``column_n``, ``time_offset_n`` (s from t0),
    ``hit_world_n3`` (noise-free world hit), ``semantic_n``, ``object_id_n``, ``tri_id_n``,
    ``range_n`` (measured), ``true_range_n``, ``ray_index_n`` (= column * L + laser, a row of
    ``ray_dirs_local_r3``). Per scan: ``t0``, ``t_ref``, ``T_ref_44`` (sensor pose at t_ref),
    ``column_poses_c44`` (sensor pose of every column), ``column_time_c`` (s from t0),
    ``column_azimuth_c`` (rad), ``ray_dirs_local_r3`` (unit beam directions of all rays).
    """

    points_n3: F64
    intensity_n: NDArray[np.uint8]
    laser_id_n: NDArray[np.uint8]
    column_n: NDArray[np.int32]
    time_offset_n: F64
    semantic_n: NDArray[np.uint8]
    object_id_n: NDArray[np.int32]
    tri_id_n: NDArray[np.int64]
    range_n: F64
    true_range_n: F64
    ray_index_n: NDArray[np.int64]
    t0: float
    t_ref: float
    T_ref_44: F64
    column_poses_c44: F64
    column_time_c: F64
    column_azimuth_c: F64
    ray_dirs_local_r3: F64 = field(repr=False)
    beam_origin_3: F64 = field(default_factory=lambda: np.zeros(3), repr=False)

    @property
    def n_points(self) -> int:
        return len(self.range_n)

    @functools.cached_property
    def hit_world_n3(self) -> F64:
        """Noise-free hit points in the world (computed on first use: most writers skip it)."""
        d = np.take(self.ray_dirs_local_r3, self.ray_index_n, axis=0)
        return self._to_world(self.beam_origin_3 + self.true_range_n[:, None] * d)

    def world_points(self) -> F64:
        """Measured (noisy) points in the world, each with its own column's pose."""
        return self._to_world(self.points_n3)

    def _to_world(self, local_n3: F64) -> F64:
        T = self.column_poses_c44[self.column_n]
        return np.einsum("nij,nj->ni", T[:, :3, :3], local_n3) + T[:, :3, 3]

    def deskewed_points(self) -> F64:
        """Motion-compensated points: the measured world points in the frame at t_ref."""
        Tinv = invert(self.T_ref_44)
        return self.world_points() @ Tinv[:3, :3].T + Tinv[:3, 3]


# ----------------------------------------------------------------------------- poses


def interpolate_poses(knot_t_k: F64, knots_k44: F64, t_m: F64) -> F64:
    """Poses at times ``t_m`` between knots: SLERP of rotations, linear translations."""
    seg = np.clip(np.searchsorted(knot_t_k, t_m, side="right") - 1, 0, len(knot_t_k) - 2)
    span = np.maximum(knot_t_k[seg + 1] - knot_t_k[seg], 1e-300)
    a = np.clip((t_m - knot_t_k[seg]) / span, 0.0, 1.0)
    rotvec_k3 = relative_rotvecs(knots_k44[:-1, :3, :3], knots_k44[1:, :3, :3])
    return interpolate_poses_between(knots_k44[seg], knots_k44[seg + 1], a, rotvec_k3[seg])


# ----------------------------------------------------------------------------- the sensor


class SensorModel:
    """Beam table + parameters -> scans of a scene (see the module docstring)."""

    def __init__(self, beam_table: BeamTable | str = "hdl32e",
                 params: SensorParams | None = None) -> None:
        self.table = BeamTable.load(beam_table) if isinstance(beam_table, str) else beam_table
        self.params = params or SensorParams()
        p, t = self.params, self.table
        self.columns = p.columns or t.columns
        self.rate_hz = p.rate_hz or t.rate_hz
        self.min_range = t.min_range if p.min_range is None else p.min_range
        self.max_range = t.max_range if p.max_range is None else p.max_range
        self.period = 1.0 / self.rate_hz
        self.column_time_c = np.arange(self.columns) * self.period / self.columns
        sign = -1.0 if t.rotation == "cw" else 1.0
        self.column_azimuth_c = np.mod(np.radians(p.start_azimuth_deg) + sign * 2 * np.pi
                                       * np.arange(self.columns) / self.columns, 2 * np.pi)
        #: Head rotation at each laser's firing time after its column's (step 1), radians.
        self.laser_azimuth_offset_l = sign * 2 * np.pi * self.rate_hz * t.firing_offset_s_l
        self.elevation_l = np.radians(t.elevation_deg_l)
        self.dirs_local_cl3 = self._directions()
        self.dirs_local_r3 = self.dirs_local_cl3.reshape(-1, 3)
        L = t.n_lasers
        self.laser_r = np.tile(np.arange(L, dtype=np.uint8), self.columns)
        self.column_r = np.repeat(np.arange(self.columns, dtype=np.int32), L)
        self.time_r = (self.column_time_c[:, None] + t.firing_offset_s_l[None, :]).reshape(-1)
        self.beam_origin = np.asarray(p.beam_origin, dtype=np.float64)

    @property
    def n_rays(self) -> int:
        return self.columns * self.table.n_lasers

    def _directions(self) -> F64:
        """(C, L, 3) unit beam directions in the sensor frame (firing-time azimuths)."""
        a = self.column_azimuth_c[:, None] + self.laser_azimuth_offset_l[None, :]
        e = self.elevation_l[None, :]
        return np.stack(np.broadcast_arrays(np.cos(e) * np.cos(a), np.cos(e) * np.sin(a),
                                            np.sin(e)), axis=-1)

    def column_poses(self, pose_at: PoseSource, t0: float) -> F64:
        """(C, 4, 4) sensor pose of every column (see module docstring, step 2)."""
        if callable(pose_at):
            if self.params.pose_knots == 0:
                return np.stack([np.asarray(pose_at(t0 + t), np.float64)
                                 for t in self.column_time_c])
            knot_t = np.linspace(0.0, self.period, self.params.pose_knots)
            knots = np.stack([np.asarray(pose_at(t0 + t), np.float64) for t in knot_t])
            return interpolate_poses(knot_t, knots, self.column_time_c)
        if isinstance(pose_at, tuple | list):
            knots = np.stack([np.asarray(T, np.float64) for T in pose_at])
            return interpolate_poses(np.array([0.0, self.period]), knots, self.column_time_c)
        T = np.asarray(pose_at, dtype=np.float64)
        if T.shape != (4, 4):
            raise ConfigError(f"scan: pose_at must be a 4x4 pose, a pair, or a callable; got "
                              f"shape {T.shape}")
        return np.broadcast_to(T, (self.columns, 4, 4))

    def reference_pose(self, pose_at: PoseSource, t0: float, poses_c44: F64) -> tuple[float, F64]:
        t_ref = t0 if self.params.reference == "start" else t0 + self.period
        if callable(pose_at):
            return t_ref, np.asarray(pose_at(t_ref), dtype=np.float64)
        if isinstance(pose_at, tuple | list):
            idx = 0 if self.params.reference == "start" else 1
            return t_ref, np.asarray(pose_at[idx], dtype=np.float64)
        return t_ref, np.asarray(poses_c44[0])

    def scan(self, backend: RaycastBackend, pose_at: PoseSource, t0: float,
             rng: np.random.Generator) -> Scan:
        """Simulate one revolution starting at ``t0`` (see the module docstring)."""
        poses = self.column_poses(pose_at, t0)
        t_ref, T_ref = self.reference_pose(pose_at, t0, poses)
        origins, dirs = self._world_rays(poses, poses.strides[0] == 0)
        hits = backend.cast(origins, dirs, self.max_range, unit=True)
        ray, tri, r_true, r_meas, intensity = self._returns(backend.scene, hits, rng)
        scene = backend.scene
        points = np.take(self.dirs_local_r3, ray, axis=0)
        points *= r_meas[:, None]
        if self.beam_origin.any():
            points += self.beam_origin
        return Scan(
            points_n3=points, intensity_n=intensity, laser_id_n=np.take(self.laser_r, ray),
            column_n=np.take(self.column_r, ray), time_offset_n=np.take(self.time_r, ray),
            semantic_n=np.take(scene.semantic_f, tri),
            object_id_n=np.take(scene.object_id_f, tri), tri_id_n=tri, range_n=r_meas,
            true_range_n=r_true, ray_index_n=ray, t0=float(t0),
            t_ref=float(t_ref), T_ref_44=T_ref, column_poses_c44=poses,
            column_time_c=self.column_time_c, column_azimuth_c=self.column_azimuth_c,
            ray_dirs_local_r3=self.dirs_local_r3, beam_origin_3=self.beam_origin)

    def _world_rays(self, poses_c44: F64, static: bool) -> tuple[F64, F64]:
        """World ray origins, (3,) if static else one per column (C, 3), and unit directions
        (R, 3) in column-major ray order."""
        # Not one (R, 3) @ (3, 3) matmul: OpenBLAS threads spin after a large product and
        # halve the speed of the next 2-thread ray cast.
        R = poses_c44[:1, :3, :3] if static else poses_c44[:, :3, :3]
        dirs = np.empty((self.n_rays, 3))
        column_directions_kernel(np.ascontiguousarray(R), self.dirs_local_cl3, dirs)
        origins = R @ self.beam_origin + poses_c44[: len(R), :3, 3]
        return (origins[0] if static else origins), dirs

    def _returns(self, scene: Scene, hits: RayHits, rng: np.random.Generator
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], F64, F64, NDArray[np.uint8]]:
        """Steps 3-6: (kept rays, triangles, true range, measured range, intensity) of the
        rays whose true range is in [min_range, max_range]. Two uniform draws per ray (float32:
        2^-24 resolution) decide the drop and dither the intensity (uniform, same std as
        ``intensity_noise``); survivors get Gaussian range noise. The compiled loop
        (:func:`synth.sensor.kernels.returns_kernel`) evaluates
        :meth:`expected_drop_probability`."""
        p, n = self.params, len(hits.range_n)
        uniform_2n = rng.random((2, n), dtype=np.float32)
        ray, tri, r_true = np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n)
        intensity = np.empty(n, np.uint8)
        m = returns_kernel(hits.range_n, hits.tri_id_n, hits.cos_n, scene.reflectivity_f,
                           float(self.min_range), float(self.max_range), 1.0 / p.falloff_range,
                           p.drop_probability, p.low_return_drop, 1.0 / p.low_return_threshold,
                           p.intensity_noise * np.sqrt(12.0), 255.0 * p.intensity_gain,
                           uniform_2n, ray, tri, r_true, intensity)
        r_true = r_true[:m]
        r_meas = rng.standard_normal(m)
        r_meas *= p.range_noise_sigma
        r_meas += r_true
        return ray[:m], tri[:m], r_true, r_meas, intensity[:m]

    def expected_drop_probability(self, strength_n: NDArray[np.floating]) -> NDArray[np.floating]:
        """Drop probability of returns with the given strengths (step 6), in their dtype."""
        p = self.params
        prob = strength_n * (-1.0 / p.low_return_threshold)
        prob += 1.0
        np.clip(prob, 0.0, 1.0, out=prob)
        prob *= (1 - p.drop_probability) * p.low_return_drop
        prob += p.drop_probability
        return prob


# ----------------------------------------------------------------------------- column arrays


@dataclass
class ColumnArrays:
    """A scan as per-column arrays (the layout of Oxford's velodyne png files).

    ``ranges_lc`` metres (0 = no return), ``intensity_lc`` uint8, rows in ``laser_id_l`` order,
    ``elevation_l`` radians of the rows, ``azimuth_c`` radians (sensor frame, counter-clockwise
    from +x; the column's first firing), ``timestamp_c`` absolute seconds of each column's
    firing, ``azimuth_offset_l`` radians the head turns until each row's laser fires.
    For Oxford's reader (x = sin(a) r cos(e), y = -cos(a) r cos(e)) the column angle is
    a = azimuth_c + pi/2 (mod 2 pi), and Oxford's z offset of -0.090805 m corresponds to
    ``SensorParams(beam_origin=(0, 0, -0.090805))``.
    """

    ranges_lc: F64
    intensity_lc: NDArray[np.uint8]
    azimuth_c: F64
    timestamp_c: F64
    elevation_l: F64
    laser_id_l: NDArray[np.int64]
    azimuth_offset_l: F64


def column_arrays(scan: Scan, model: SensorModel, order: str = "laser_id") -> ColumnArrays:
    """Per-column ranges/intensities of ``scan``; ``order`` "laser_id" or "elevation" (rows
    sorted by ascending elevation)."""
    L, C = model.table.n_lasers, model.columns
    ranges = np.zeros((L, C))
    intensity = np.zeros((L, C), dtype=np.uint8)
    ranges[scan.laser_id_n, scan.column_n] = scan.range_n
    intensity[scan.laser_id_n, scan.column_n] = scan.intensity_n
    if order == "laser_id":
        rows = np.arange(L)
    elif order == "elevation":
        rows = np.argsort(model.elevation_l, kind="stable")
    else:
        raise ConfigError(f"column_arrays: order must be 'laser_id' or 'elevation', got {order!r}")
    return ColumnArrays(ranges[rows], intensity[rows], model.column_azimuth_c.copy(),
                        scan.t0 + model.column_time_c, model.elevation_l[rows], rows,
                        model.laser_azimuth_offset_l[rows])


def points_from_columns(cols: ColumnArrays, beam_origin: ArrayLike = (0.0, 0.0, 0.0)) -> F64:
    """Inverse of :func:`column_arrays` for the returned cells (round-trip checks)."""
    e = cols.elevation_l[:, None]
    a = cols.azimuth_c[None, :] + cols.azimuth_offset_l[:, None]
    r = cols.ranges_lc
    pts = np.stack([r * np.cos(e) * np.cos(a), r * np.cos(e) * np.sin(a),
                    r * np.sin(e) * np.ones_like(a)], axis=-1)
    return pts[r > 0] + np.asarray(beam_origin, dtype=np.float64)
