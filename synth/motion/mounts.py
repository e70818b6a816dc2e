"""Frames of the two dataset layouts: where the sensors sit and which world the files use.

The simulation works in the city frame (x, y horizontal, z up) with FLU platform bodies (x
forward, y left, z up; origin at the middle of the (rear) axle, see ``synth.motion.platform``)
and the sensor frame of :class:`synth.sensor.model.SensorModel` (x forward, y left, z up),
written S below.

NCLT layout (the files' z-down conventions, as the NCLT devkit reads them: it plots -z, and
KISS-ICP flips y and z of every scan and pose to get z up): points of ``velodyne_sync`` and
``velodyne_hits.bin`` are in the velodyne frame ``FLIP S`` (x forward, y right, z down); the
ground truth is its pose in the NED-like world ``FLIP city``, ``T = FLIP @ T_city_S @ FLIP``
(see ``synth/output/generate.py``). Body = sensor: the mount is the platform's
``T_body_sensor_44``.

Oxford layout (Radar RobotCar conventions, :mod:`leader.data.formats.oxford`):

* the vehicle frame V is FRD (x forward, y right, z down); it sits at
  :data:`VEHICLE_IN_BODY_XYZ` in the car body (the front of the roof), so the published lidar
  extrinsics put the two HDL-32E ~1.9 m above the road and the INS just above the rear axle;
* a lidar frame L is the one of the Oxford SDK point model (z down, x roughly backwards with
  the published yaw of ~ -pi); its points are ``p_L = FLIP p_S`` (S spins about +z up, L about
  +z down), so ``T_world_L = T_world_S @ FLIP`` and ``T_body_S = T_body_V @ T_V_L @ FLIP``;
* the world is NED with a UTM-sized origin (:data:`UTM_ORIGIN_NED`): north = x_city + N0,
  east = E0 - y_city, down = D0 - z_city, i.e. ``T_ned_city = Trans(N0, E0, D0) @ FLIP``. The
  offset is only ever added in float64.

INS poses are ``T_ned_ins = T_ned_V @ T_V_ins`` so that the SDK relation ``T_ned_L =
T_ned_ins @ inv(T_V_ins) @ T_V_L`` holds exactly.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.data.formats import oxford
from leader.errors import ConfigError
from synth.motion.trajectory import FLIP_44

F64 = NDArray[np.float64]

#: Northing, easting, down of the city origin (a UTM-sized offset like Oxford's: 5.7357e6 m N).
UTM_ORIGIN_NED = (5735700.0, 620000.0, -110.0)
#: Origin of the Oxford vehicle frame in the car body (FLU, m): front of the roof.
VEHICLE_IN_BODY_XYZ = (1.6, 0.0, 1.3)
OXFORD_LIDARS = ("velodyne_left", "velodyne_right")


def compose(A_n44: ArrayLike, B_n44: ArrayLike) -> F64:
    """``A @ B`` for one or many poses on either side (broadcast), with elementwise products
    instead of BLAS.

    The same expression for a single pose and for a batch, so the ground truth written for a
    sequence is bit-identical to the pose used for its scans (and no BLAS threads are woken
    next to the ray caster's).
    """
    A = np.asarray(A_n44, dtype=np.float64)
    B = np.asarray(B_n44, dtype=np.float64)
    out = A[..., :, 0, None] * B[..., 0, None, :]
    for k in range(1, 4):
        out = out + A[..., :, k, None] * B[..., k, None, :]
    return out


def translation(xyz: ArrayLike) -> F64:
    T = np.eye(4)
    T[:3, 3] = np.asarray(xyz, dtype=np.float64)
    return T


def T_ned_city() -> F64:  # noqa: N802 (the project's pose naming)
    """City frame (z up) -> Oxford NED world with the UTM-sized origin."""
    return compose(translation(UTM_ORIGIN_NED), FLIP_44)


def T_body_vehicle() -> F64:  # noqa: N802
    """Car body (FLU) -> Oxford vehicle frame (FRD)."""
    return compose(translation(VEHICLE_IN_BODY_XYZ), FLIP_44)


def oxford_body_sensor(lidar: str) -> F64:
    """``T_body_S`` of an Oxford lidar from the published extrinsics (module docstring)."""
    if lidar not in OXFORD_LIDARS:
        raise ConfigError(f"oxford lidar: expected one of {OXFORD_LIDARS}, got {lidar!r}")
    return compose(compose(T_body_vehicle(), oxford.extrinsic_pose(lidar)), FLIP_44)


def nclt_sensor_poses(T_city_S_n44: ArrayLike) -> F64:
    """Poses of the NCLT velodyne frame (FLIP S) in the NED-like world (FLIP city)."""
    return compose(compose(FLIP_44, T_city_S_n44), FLIP_44)


def nclt_points(points_n3: ArrayLike) -> F64:
    """Points of S in the NCLT velodyne frame FLIP S (x forward, y right, z down): exact."""
    return np.asarray(points_n3, dtype=np.float64) * np.diag(FLIP_44)[:3]


def oxford_lidar_poses(T_city_S_n44: ArrayLike) -> F64:
    """Poses of the Oxford lidar frame L in the NED world from poses of S in the city."""
    return compose(compose(T_ned_city(), T_city_S_n44), FLIP_44)


def oxford_ins_poses(T_city_body_n44: ArrayLike) -> F64:
    """INS poses ``T_ned_ins = T_ned_city @ T_city_body @ T_body_V @ T_V_ins``."""
    T_body_ins = compose(T_body_vehicle(), oxford.extrinsic_pose("ins"))
    return compose(compose(T_ned_city(), T_city_body_n44), T_body_ins)
