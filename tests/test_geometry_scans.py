"""Synthetic HDL-32E-like scans with exact ground truth, shared by the geometry/preprocess tests.

The world frame has the ground at z = 0 and the sensor at (0, 0, h). Rays are cast analytically
against the ground plane, axis-aligned boxes (buildings, cars, walls) and vertical cylinders
(poles). A tilted sensor is modelled by rotating the beam directions into the world with
``R_tilt``; the returned points are in the SENSOR frame, so the ground normal seen by the
sensor is ``R_tilt^T e_z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from leader.geometry.se3 import axis_angle_to_matrix, rot_z

HDL32_ELEVATIONS_DEG = -30.67 + np.arange(32) * (4.0 / 3.0)  # -30.67 .. +10.67


@dataclass(frozen=True)
class SyntheticScan:
    points_n3: np.ndarray  # sensor frame
    intensity_n: np.ndarray  # 0..255 like NCLT's uint8
    is_ground_n: np.ndarray
    R_tilt_33: np.ndarray  # sensor -> world-aligned rotation
    sensor_height: float


def beam_directions(n_azimuth: int, phase: float = 0.5) -> np.ndarray:
    """Unit beam directions (32 * n_azimuth, 3) of an HDL-32E in its own frame.

    ``phase`` (in columns) offsets the firing azimuths: with a rational phase some columns
    would sit exactly on azimuth-bin boundaries (e.g. 720 columns, 1024 bins, phase 0.5).
    """
    elev = np.radians(HDL32_ELEVATIONS_DEG)[None, :]
    az = (np.arange(n_azimuth) + phase)[:, None] * (2 * np.pi / n_azimuth)
    dirs = np.stack(
        [np.cos(elev) * np.cos(az), np.cos(elev) * np.sin(az), np.sin(elev) + 0 * az], axis=-1
    )
    return dirs.reshape(-1, 3)


def _hit_ground(o: np.ndarray, d: np.ndarray, z: float = 0.0) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (z - o[2]) / d[:, 2]
    return np.where(t > 0, t, np.inf)


def _hit_boxes(o: np.ndarray, d: np.ndarray, boxes_b23: np.ndarray) -> np.ndarray:
    """Slab test: entry distance of each ray into the nearest box (inf if none)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d  # (R, 3)
        t0 = (boxes_b23[None, :, 0, :] - o) * inv[:, None, :]
        t1 = (boxes_b23[None, :, 1, :] - o) * inv[:, None, :]
    t_near = np.nanmax(np.minimum(t0, t1), axis=2)
    t_far = np.nanmin(np.maximum(t0, t1), axis=2)
    hit = (t_near <= t_far) & (t_near > 0)
    return np.where(hit, t_near, np.inf).min(axis=1, initial=np.inf)


def _hit_poles(o: np.ndarray, d: np.ndarray, poles_p4: np.ndarray) -> np.ndarray:
    """Vertical cylinders (cx, cy, radius, height) standing on z = 0."""
    best = np.full(len(d), np.inf)
    for cx, cy, radius, height in poles_p4:
        ox, oy = o[0] - cx, o[1] - cy
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (ox * d[:, 0] + oy * d[:, 1])
        c = ox**2 + oy**2 - radius**2
        disc = b**2 - 4 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-b - np.sqrt(disc)) / (2 * a)
        z = o[2] + t * d[:, 2]
        ok = (disc > 0) & (t > 0) & (z >= 0) & (z <= height)
        best = np.where(ok & (t < best), t, best)
    return best


def random_scene(rng: np.random.Generator, n_boxes: int = 12, n_poles: int = 8):
    """Boxes (B, 2, 3) [min, max] corners and poles (P, 4) around the origin, off the sensor."""
    boxes = []
    for _ in range(n_boxes):
        r, a = rng.uniform(6, 40), rng.uniform(0, 2 * np.pi)
        cx, cy = r * np.cos(a), r * np.sin(a)
        sx, sy, sz = rng.uniform(1.5, 10), rng.uniform(1.5, 10), rng.uniform(1.5, 12)
        boxes.append([[cx - sx / 2, cy - sy / 2, 0.0], [cx + sx / 2, cy + sy / 2, sz]])
    poles = []
    for _ in range(n_poles):
        r, a = rng.uniform(4, 25), rng.uniform(0, 2 * np.pi)
        poles.append([r * np.cos(a), r * np.sin(a), rng.uniform(0.1, 0.25), rng.uniform(3, 8)])
    return np.array(boxes, dtype=np.float64).reshape(-1, 2, 3), np.array(poles).reshape(-1, 4)


def random_tilt(rng: np.random.Generator, max_tilt_deg: float) -> np.ndarray:
    """Random yaw, then a tilt of up to ``max_tilt_deg`` about a random horizontal axis."""
    phi = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(phi), np.sin(phi), 0.0])
    tilt = np.radians(rng.uniform(0, max_tilt_deg))
    return axis_angle_to_matrix(axis, tilt) @ rot_z(rng.uniform(-np.pi, np.pi))


def synthetic_scan(
    seed: int,
    R_tilt_33: np.ndarray | None = None,
    sensor_height: float = 1.8,
    n_azimuth: int = 720,
    ground: bool = True,
    ceiling: float | None = None,
    range_noise: float = 0.01,
    max_range: float = 100.0,
) -> SyntheticScan:
    """Cast one HDL-32E sweep in a random scene; points returned in the sensor frame."""
    rng = np.random.default_rng(seed)
    R = np.eye(3) if R_tilt_33 is None else np.asarray(R_tilt_33, dtype=np.float64)
    boxes, poles = random_scene(rng)
    if not ground:  # walls reaching far below the sensor, no floor: nothing looks like ground
        boxes = np.array([[[-60, 30, -80], [60, 31, 20]], [[-60, -31, -80], [60, -30, 20]],
                          [[30, -60, -80], [31, 60, 20]], [[-31, -60, -80], [-30, 60, 20]]],
                         dtype=np.float64)  # fmt: skip
    origin = np.array([0.0, 0.0, sensor_height])
    dirs_s = beam_directions(n_azimuth, phase=rng.uniform(0.0, 1.0))
    dirs_w = dirs_s @ R.T
    t_ground = _hit_ground(origin, dirs_w) if ground else np.full(len(dirs_w), np.inf)
    t_all = [t_ground, _hit_boxes(origin, dirs_w, boxes)]
    if ground:
        t_all.append(_hit_poles(origin, dirs_w, poles))
    if ceiling is not None:
        t_all.append(_hit_ground(origin, dirs_w, sensor_height + ceiling))
    t_stack = np.stack(t_all)
    t = t_stack.min(axis=0)
    is_ground = (t_stack.argmin(axis=0) == 0) & np.isfinite(t_ground)
    keep = np.isfinite(t) & (t < max_range)
    t = t + rng.normal(scale=range_noise, size=t.shape)
    pts = dirs_s[keep] * t[keep, None]
    inten = np.where(is_ground[keep], 40.0, 120.0) + rng.uniform(0, 30, size=keep.sum())
    return SyntheticScan(pts, np.round(inten), is_ground[keep], R, sensor_height)


def test_synthetic_scan_has_ground_at_the_sensor_height() -> None:
    scan = synthetic_scan(0)
    assert 0.4 < scan.is_ground_n.mean() < 0.95  # some structure besides the ground
    z_ground = scan.points_n3[scan.is_ground_n, 2]
    assert abs(np.median(z_ground) + scan.sensor_height) < 0.01
    elev = np.degrees(np.arctan2(scan.points_n3[:, 2], np.hypot(*scan.points_n3[:, :2].T)))
    assert elev.min() > -31.0 and elev.max() < 11.0


def test_synthetic_scan_tilt_moves_ground_normal() -> None:
    R = axis_angle_to_matrix([1.0, 0.0, 0.0], np.radians(10.0))
    scan = synthetic_scan(1, R_tilt_33=R)
    g = scan.points_n3[scan.is_ground_n]
    n = np.linalg.svd(g - g.mean(axis=0), full_matrices=False)[2][2]
    n = n if n[2] > 0 else -n
    expected = R.T @ np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(n @ expected, -1, 1))) < 0.2
