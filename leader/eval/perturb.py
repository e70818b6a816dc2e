"""Test-time scan perturbations (paper Table 5, supplementary Table S1) as pure functions.

Every perturbation maps a scan (N, 4) x y z i (float64, sensor frame) and a random generator
to ``(perturbed scan, A_44)``: the perturbed points are ``A p`` for the kept points (plus any
noise), so the sensor that would record the perturbed scan has the pose ``T_gt @ inv(A)``.
A is the identity for crops, dropout and noise. Random parameters are drawn from the generator
before the points are touched, so ``A`` does not depend on the points (see
:class:`FramePerturbation`, which maps the ground truth without reading the scan).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from leader.data.sequence import Frame
from leader.errors import ConfigError, GeometryError
from leader.geometry.se3 import invert, make_pose, rot_x, rot_y, rot_z

F64 = NDArray[np.float64]
Perturbed = tuple[F64, F64]


def _scan(points_xyzi_n4: ArrayLike) -> F64:
    scan = np.array(points_xyzi_n4, dtype=np.float64)
    if scan.ndim != 2 or scan.shape[1] != 4:
        raise GeometryError(f"points_xyzi_n4: expected shape (N, 4), got {scan.shape}")
    return scan


def rotate(points_xyzi_n4: ArrayLike, R_33: F64) -> Perturbed:
    """The scan rotated by R about the sensor origin."""
    scan = _scan(points_xyzi_n4)
    scan[:, :3] = scan[:, :3] @ np.ascontiguousarray(R_33.T)
    return scan, make_pose(R_33, np.zeros(3))


def turn_yaw(points_xyzi_n4: ArrayLike, angle_rad: float) -> Perturbed:
    """Yaw: the scan turned about the sensor's z axis."""
    return rotate(points_xyzi_n4, rot_z(float(angle_rad)))


def random_yaw(points_xyzi_n4: ArrayLike, rng: np.random.Generator) -> Perturbed:
    """Yaw uniform in [-pi, pi)."""
    return turn_yaw(points_xyzi_n4, rng.uniform(-np.pi, np.pi))


def tilt_33(pitch_rad: float, roll_rad: float) -> F64:
    """R_y(pitch) @ R_x(roll): a tilt of the sensor's z axis (vehicle vibration)."""
    return rot_y(float(pitch_rad)) @ rot_x(float(roll_rad))


def tilt(points_xyzi_n4: ArrayLike, pitch_rad: float, roll_rad: float) -> Perturbed:
    """Pitch and roll: the scan rotated by :func:`tilt_33`."""
    return rotate(points_xyzi_n4, tilt_33(pitch_rad, roll_rad))


def random_tilt(points_xyzi_n4: ArrayLike, rng: np.random.Generator,
                max_deg: float = 10.0) -> Perturbed:
    """Pitch and roll each uniform in [-max_deg, max_deg] (Table 5: +-10 deg)."""
    pitch, roll = np.deg2rad(rng.uniform(-max_deg, max_deg, 2))
    return tilt(points_xyzi_n4, pitch, roll)


def crop_fov(points_xyzi_n4: ArrayLike, fov_deg: float = 180.0) -> Perturbed:
    """Keep the points whose azimuth lies within fov/2 of the forward x axis (180: x >= 0)."""
    if not 0 < fov_deg <= 360:
        raise ConfigError(f"fov_deg: expected a value in (0, 360], got {fov_deg}")
    scan = _scan(points_xyzi_n4)
    azimuth_n = np.abs(np.arctan2(scan[:, 1], scan[:, 0]))
    return scan[azimuth_n <= np.deg2rad(fov_deg) / 2], np.eye(4)


def drop_points(points_xyzi_n4: ArrayLike, fraction: float, rng: np.random.Generator
                ) -> Perturbed:
    """Remove ``round(fraction * N)`` points chosen uniformly without replacement (order kept)."""
    if not 0 <= fraction < 1:
        raise ConfigError(f"fraction: expected a value in [0, 1), got {fraction}")
    scan = _scan(points_xyzi_n4)
    n_drop = round(float(fraction) * len(scan))
    keep = np.ones(len(scan), dtype=bool)
    keep[rng.choice(len(scan), n_drop, replace=False)] = False
    return scan[keep], np.eye(4)


def random_dropout(points_xyzi_n4: ArrayLike, rng: np.random.Generator,
                   low: float = 0.1, high: float = 0.5) -> Perturbed:
    """Dropout of a fraction uniform in [low, high] (Table 5: up to 50 %)."""
    return drop_points(points_xyzi_n4, rng.uniform(low, high), rng)


def gaussian_noise(points_xyzi_n4: ArrayLike, rng: np.random.Generator,
                   sigma_m: float = 0.05) -> Perturbed:
    """Independent N(0, sigma^2) on x, y and z of every point (Table 5: 0.05 m)."""
    if not sigma_m >= 0:
        raise ConfigError(f"sigma_m: expected >= 0, got {sigma_m}")
    scan = _scan(points_xyzi_n4)
    scan[:, :3] += rng.normal(0.0, sigma_m, (len(scan), 3))
    return scan, np.eye(4)


PerturbFn = Callable[[F64, np.random.Generator], Perturbed]


@dataclass(frozen=True)
class Perturbation:
    """A registered perturbation: its name, the row label of the paper's tables, the function."""

    name: str
    label: str
    fn: PerturbFn


def _fixed_yaw(deg: float) -> PerturbFn:
    return lambda scan, rng: turn_yaw(scan, np.deg2rad(deg))


PERTURBATIONS: dict[str, Perturbation] = {p.name: p for p in (
    Perturbation("none", "Baseline", lambda scan, rng: (_scan(scan), np.eye(4))),
    Perturbation("yaw180", "Yaw +180 deg", _fixed_yaw(180.0)),
    Perturbation("random_yaw", "Random yaw", random_yaw),
    Perturbation("fov180", "180 deg FOV", lambda scan, rng: crop_fov(scan, 180.0)),
    Perturbation("dropout", "Random dropout (10-50 %)", random_dropout),
    Perturbation("noise", "Gaussian noise (sigma 0.05 m)", gaussian_noise),
    Perturbation("pitch_roll", "Pitch/roll perturbation (+-10 deg)", random_tilt),
)}


def yaw_perturbation(deg: float) -> Perturbation:
    """A fixed yaw turn (supplementary Table S1 rows)."""
    return Perturbation(f"yaw{deg:g}", f"Yaw {deg:+g} deg", _fixed_yaw(deg))


def get_perturbation(name: str) -> Perturbation:
    if name in PERTURBATIONS:
        return PERTURBATIONS[name]
    raise ConfigError(f"perturbation: expected one of {sorted(PERTURBATIONS)}, got {name!r}")


@dataclass(frozen=True)
class FramePerturbation:
    """A perturbation applied to evaluation frames, reproducible per (seed, name, timestamp).

    ``__call__`` is an evaluation ScanTransform; :meth:`frame` gives the frame with the
    ground-truth pose of the perturbed scan, ``T_gt @ inv(A)``.
    """

    perturbation: Perturbation
    seed: int = 0

    def rng(self, frame: Frame) -> np.random.Generator:
        name_key = zlib.crc32(self.perturbation.name.encode())
        return np.random.default_rng([self.seed, name_key, frame.timestamp % 2**63])

    def __call__(self, xyzi_n4: F64, frame: Frame) -> F64:
        return self.perturbation.fn(xyzi_n4, self.rng(frame))[0]

    def frame(self, f: Frame) -> Frame:
        _, A_44 = self.perturbation.fn(np.zeros((0, 4)), self.rng(f))
        return Frame(f.sequence, f.timestamp, f.pose_44 @ invert(A_44), f.path)
