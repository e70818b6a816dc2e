"""Timed sequences of body poses: interpolation, resampling, cropping, sensor poses.

A :class:`Trajectory` holds body->world poses ``T_world_body`` in float64 at strictly increasing
integer microsecond timestamps (the unit of NCLT and Oxford). Between samples a pose is
interpolated like :func:`leader.geometry.se3.interpolate_pose` (SLERP on the rotation, linear on
the translation), vectorised over many query times.

:func:`from_ground_truth` turns a real ground-truth trajectory (e.g. an SGLoc h5 file) into one
that fits into a generated city: crop a window, convert NED-like frames to the z-up world,
subtract an offset in float64, and optionally replay it over the synthetic terrain.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from leader.errors import ConfigError, GeometryError
from leader.geometry.se3 import interpolate_poses_between, is_rotation, relative_rotvecs

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# Rotation by pi about x: maps a NED-like world (x north, y east, z down) and an FRD body frame
# (x forward, y right, z down) to z-up frames (x north, y west, z up) and FLU.
FLIP_44 = np.diag([1.0, -1.0, -1.0, 1.0])


class HeightField(Protocol):
    """What the kinematic replay needs from ``synth.world.terrain.Terrain``."""

    def height(self, xy_n2: ArrayLike) -> np.ndarray: ...

    def normal(self, xy_n2: ArrayLike) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Body->world poses ``poses_n44`` (float64) at ``times_us`` (int64, strictly increasing)."""

    times_us: I64
    poses_n44: F64
    _rotvecs_n3: F64 = field(init=False, repr=False, compare=False)  # sample i -> i + 1

    def __post_init__(self) -> None:
        times = np.asarray(self.times_us)
        poses = np.asarray(self.poses_n44, dtype=np.float64)
        if times.ndim != 1 or not np.issubdtype(times.dtype, np.integer):
            raise GeometryError(f"Trajectory.times_us: expected int64 (N,), got {times.dtype} "
                                f"{times.shape}")
        if poses.shape != (len(times), 4, 4):
            raise GeometryError(f"Trajectory.poses_n44: expected ({len(times)}, 4, 4), "
                                f"got {poses.shape}")
        if len(times) == 0:
            raise GeometryError("Trajectory.times_us: expected at least one sample")
        if np.any(np.diff(times) <= 0):
            raise GeometryError("Trajectory.times_us: expected strictly increasing timestamps")
        if not np.all(np.isfinite(poses)):
            raise GeometryError("Trajectory.poses_n44: contains NaN or infinite values")
        object.__setattr__(self, "times_us", times.astype(np.int64))
        object.__setattr__(self, "poses_n44", poses)
        R = poses[:, :3, :3]
        object.__setattr__(self, "_rotvecs_n3", relative_rotvecs(R[:-1], R[1:]))

    def __len__(self) -> int:
        return len(self.times_us)

    @property
    def positions_n3(self) -> F64:
        return self.poses_n44[:, :3, 3]

    @property
    def duration_s(self) -> float:
        return float(self.times_us[-1] - self.times_us[0]) * 1e-6

    def pose_at(self, t_us: ArrayLike) -> F64:
        """Poses at query times (scalar -> (4, 4), array -> (M, 4, 4)), clamped to the ends.

        Exactly the stored pose at a sample time; SLERP + linear interpolation in between.
        """
        t = np.asarray(t_us, dtype=np.int64)
        idx_m, alpha_m = self._bracket(t.reshape(-1))
        out = self._interpolate(idx_m, alpha_m)
        return out[0] if t.ndim == 0 else out.reshape(*t.shape, 4, 4)

    def _bracket(self, t_m: I64) -> tuple[I64, F64]:
        """Index i of the sample at or before each time and the fraction towards sample i+1."""
        times = self.times_us
        idx = np.clip(np.searchsorted(times, t_m, side="right") - 1, 0, len(times) - 1)
        nxt = np.minimum(idx + 1, len(times) - 1)
        span = (times[nxt] - times[idx]).astype(np.float64)
        rel = (t_m - times[idx]).astype(np.float64)
        alpha = np.where(span > 0, np.clip(rel / np.where(span > 0, span, 1.0), 0.0, 1.0), 0.0)
        return idx, alpha

    def _interpolate(self, idx_m: I64, alpha_m: F64) -> F64:
        out = self.poses_n44[idx_m]  # at a sample time: the stored pose itself, bit for bit
        between = np.flatnonzero(alpha_m > 0.0)  # never at the last sample (alpha 0 there)
        if len(between):
            i = idx_m[between]
            out[between] = interpolate_poses_between(self.poses_n44[i], self.poses_n44[i + 1],
                                                     alpha_m[between], self._rotvecs_n3[i])
        return out

    def resample(self, rate_hz: float, start_us: int | None = None) -> Trajectory:
        """Poses at a fixed rate from ``start_us`` (default: the first sample) to the end."""
        if not rate_hz > 0:
            raise ConfigError(f"resample.rate_hz: expected > 0, got {rate_hz}")
        t0 = int(self.times_us[0]) if start_us is None else int(start_us)
        period_us = 1e6 / rate_hz
        n = int(np.floor((int(self.times_us[-1]) - t0) / period_us + 1e-9)) + 1
        if n < 1:
            raise ConfigError(f"resample.start_us: {t0} lies after the last sample")
        times = t0 + np.round(np.arange(n) * period_us).astype(np.int64)
        return Trajectory(times, self.pose_at(times))

    def crop(self, start_us: int | None = None, end_us: int | None = None) -> Trajectory:
        """Samples with start_us <= t <= end_us (None: open end)."""
        keep = np.ones(len(self), dtype=bool)
        if start_us is not None:
            keep &= self.times_us >= start_us
        if end_us is not None:
            keep &= self.times_us <= end_us
        if not keep.any():
            raise ConfigError(f"crop: no sample within [{start_us}, {end_us}]")
        return Trajectory(self.times_us[keep], self.poses_n44[keep])

    def sensor_poses(self, T_body_sensor_44: ArrayLike) -> F64:
        """Sensor->world poses: T_world_sensor = T_world_body @ T_body_sensor."""
        T_bs = np.asarray(T_body_sensor_44, dtype=np.float64)
        if T_bs.shape != (4, 4) or not is_rotation(T_bs[:3, :3]):
            raise GeometryError("sensor_poses.T_body_sensor_44: expected a rigid 4x4 transform")
        return self.poses_n44 @ T_bs

    def sensor_trajectory(self, T_body_sensor_44: ArrayLike) -> Trajectory:
        """The trajectory of a sensor rigidly mounted on the body."""
        return Trajectory(self.times_us, self.sensor_poses(T_body_sensor_44))

    def pose_source(self, T_body_sensor_44: ArrayLike | None = None) -> Callable[[float], F64]:
        """``t_s -> T_world_sensor`` with t in seconds (the ``pose_at`` callable that
        ``synth.sensor.model.SensorModel.scan`` takes); the body pose without an extrinsic."""
        T_bs = np.eye(4) if T_body_sensor_44 is None else np.asarray(T_body_sensor_44,
                                                                     dtype=np.float64)

        def at(t_s: float) -> F64:
            return self.pose_at(round(t_s * 1e6)) @ T_bs

        return at

    def transformed(self, T_new_old_44: ArrayLike) -> Trajectory:
        """The same motion expressed in another world frame: T_new_old @ T_old_body."""
        return Trajectory(self.times_us, np.asarray(T_new_old_44, dtype=np.float64) @
                          self.poses_n44)


def from_ground_truth(
    poses_n44: ArrayLike,
    times_us: ArrayLike,
    city_bounds: Sequence[float],
    *,
    start_s: float = 0.0,
    duration_s: float | None = None,
    frame: str = "ned",
    margin_m: float = 10.0,
    terrain: HeightField | None = None,
    body_height_m: float = 0.25,
    follow_slope: bool = True,
) -> Trajectory:
    """A window of a real ground-truth trajectory, moved into a generated city.

    ``city_bounds`` = (xmin, ymin, xmax, ymax) of the city. The window [start_s, start_s +
    duration_s] (seconds after the first sample) is cropped; ``frame="ned"`` converts the
    NED-like world and FRD body frame of NCLT and the SGLoc Oxford files to z-up / FLU
    (``"zup"`` leaves them); the XY bounding box centre is moved onto the city centre (an
    offset subtracted in float64, so UTM magnitudes lose nothing) and z to 0. With a
    ``terrain``, the replay is kinematic over it: z = terrain height + ``body_height_m``, and
    (``follow_slope``) the real attitude is tilted onto the terrain normal. To drive the window
    with the physics platform instead, pass the result to
    ``synth.motion.platform.follow_trajectory``.
    """
    traj = _ground_truth_window(poses_n44, times_us, start_s, duration_s)
    if frame == "ned":
        traj = Trajectory(traj.times_us, FLIP_44 @ traj.poses_n44 @ FLIP_44)
    elif frame != "zup":
        raise ConfigError(f"from_ground_truth.frame: expected 'ned' or 'zup', got {frame!r}")
    traj = traj.transformed(_recentre_offset(traj.positions_n3, city_bounds, margin_m))
    if terrain is not None:
        traj = drape_on_terrain(traj, terrain, body_height_m, follow_slope)
    return traj


def _ground_truth_window(poses: ArrayLike, times: ArrayLike, start_s: float,
                         duration_s: float | None) -> Trajectory:
    P = np.asarray(poses, dtype=np.float64)
    if P.ndim == 2 and P.shape[1] == 12:  # SGLoc rows: row-major 3x4 [R|t]
        full = np.repeat(np.eye(4)[None], len(P), axis=0)
        full[:, :3, :] = P.reshape(-1, 3, 4)
        P = full
    traj = Trajectory(np.asarray(times, dtype=np.int64), P)
    t0 = int(traj.times_us[0]) + round(start_s * 1e6)
    t1 = None if duration_s is None else t0 + round(duration_s * 1e6)
    return traj.crop(t0, t1)


def _recentre_offset(pos_n3: F64, city_bounds: Sequence[float], margin_m: float) -> F64:
    """Translation moving the XY box centre onto the city centre and the lowest z to 0."""
    xmin, ymin, xmax, ymax = (float(v) for v in city_bounds)
    lo, hi = pos_n3[:, :2].min(axis=0), pos_n3[:, :2].max(axis=0)
    room = np.array([xmax - xmin, ymax - ymin]) - 2 * margin_m
    if np.any(hi - lo > room):
        raise ConfigError(f"from_ground_truth: the window spans {hi - lo} m, the city leaves "
                          f"{room} m inside a {margin_m} m margin; crop a shorter window")
    T = np.eye(4)
    T[:2, 3] = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2]) - (lo + hi) / 2
    T[2, 3] = -pos_n3[:, 2].min()
    return T


def drape_on_terrain(traj: Trajectory, terrain: HeightField, body_height_m: float,
                     follow_slope: bool = True) -> Trajectory:
    """Kinematic replay: keep XY and attitude, put the body ``body_height_m`` above the ground.

    With ``follow_slope`` the attitude is pre-multiplied by the smallest rotation taking +z onto
    the terrain normal, so the platform leans with the synthetic ground.
    """
    xy = traj.positions_n3[:, :2]
    poses = traj.poses_n44.copy()
    poses[:, 2, 3] = np.asarray(terrain.height(xy), dtype=np.float64) + body_height_m
    if follow_slope:
        n = np.asarray(terrain.normal(xy), dtype=np.float64)
        axis = np.cross(np.array([0.0, 0.0, 1.0]), n)
        angle = np.arctan2(np.linalg.norm(axis, axis=1), n[:, 2])
        R_tilt = Rotation.from_rotvec(_unit_or_zero(axis) * angle[:, None]).as_matrix()
        poses[:, :3, :3] = R_tilt @ poses[:, :3, :3]
    return Trajectory(traj.times_us, poses)


def _unit_or_zero(v_n3: F64) -> F64:
    norm = np.linalg.norm(v_n3, axis=1, keepdims=True)
    return np.where(norm > 1e-15, v_n3 / np.where(norm > 1e-15, norm, 1.0), 0.0)
