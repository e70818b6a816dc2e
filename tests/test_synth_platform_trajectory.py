"""Trajectory: interpolation, resampling, cropping, sensor poses, ground-truth windows."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import ConfigError, GeometryError
from leader.geometry.se3 import interpolate_pose, invert, pose_from_xyzrpy, random_pose
from synth.motion.platform import follow_trajectory, platform_preset
from synth.motion.trajectory import FLIP_44, Trajectory, drape_on_terrain, from_ground_truth
from synth.world.terrain import Terrain, generate_terrain


def random_trajectory(n: int, seed: int, step_us: int = 100_000) -> Trajectory:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.integers(step_us // 2, 2 * step_us, size=n)).astype(np.int64)
    poses = np.stack([random_pose(rng, 20.0) for _ in range(n)])
    return Trajectory(times, poses)


def test_pose_at_sample_times_is_exact() -> None:
    traj = random_trajectory(30, 0)
    np.testing.assert_array_equal(traj.pose_at(traj.times_us), traj.poses_n44)
    np.testing.assert_array_equal(traj.pose_at(int(traj.times_us[7])), traj.poses_n44[7])


@given(st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_pose_between_samples_is_slerp(seed: int, alpha: float) -> None:
    traj = random_trajectory(5, seed)
    k = seed % 4
    t0, t1 = int(traj.times_us[k]), int(traj.times_us[k + 1])
    t = t0 + round(alpha * (t1 - t0))
    a = (t - t0) / (t1 - t0)
    expected = interpolate_pose(traj.poses_n44[k], traj.poses_n44[k + 1], a)
    np.testing.assert_allclose(traj.pose_at(t), expected, atol=1e-9)


def test_pose_at_is_vectorised_and_clamped() -> None:
    traj = random_trajectory(10, 1)
    q = np.array([[traj.times_us[0] - 5, traj.times_us[3] + 17], [traj.times_us[-1] + 1000,
                                                                  traj.times_us[5]]])
    out = traj.pose_at(q)
    assert out.shape == (2, 2, 4, 4)
    np.testing.assert_array_equal(out[0, 0], traj.poses_n44[0])
    np.testing.assert_array_equal(out[1, 0], traj.poses_n44[-1])
    np.testing.assert_array_equal(out[1, 1], traj.poses_n44[5])
    R = out[..., :3, :3].reshape(-1, 3, 3)
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-12


def test_midpoint_of_a_constant_turn() -> None:
    A = pose_from_xyzrpy(0, 0, 0, 0, 0, 0.0)
    B = pose_from_xyzrpy(2, 4, 6, 0.2, -0.1, 1.0)
    traj = Trajectory(np.array([0, 1000], dtype=np.int64), np.stack([A, B]))
    mid = traj.pose_at(500)
    np.testing.assert_allclose(mid[:3, 3], [1, 2, 3])
    # SLERP: the rotation turns by equal halves (translation is linear in the world frame)
    np.testing.assert_allclose(A[:3, :3].T @ mid[:3, :3], mid[:3, :3].T @ B[:3, :3], atol=1e-12)


def test_resample_and_crop() -> None:
    traj = random_trajectory(40, 2)
    fast = traj.resample(50.0)
    assert np.all(np.diff(fast.times_us) == 20_000)
    assert fast.times_us[0] == traj.times_us[0] and fast.times_us[-1] <= traj.times_us[-1]
    np.testing.assert_allclose(fast.poses_n44, traj.pose_at(fast.times_us))
    t_a, t_b = int(traj.times_us[5]), int(traj.times_us[20])
    part = traj.crop(t_a, t_b)
    assert len(part) == 16 and part.times_us[0] == t_a and part.times_us[-1] == t_b
    with pytest.raises(ConfigError):
        traj.crop(int(traj.times_us[-1]) + 1)
    with pytest.raises(ConfigError):
        traj.resample(0.0)


def test_sensor_poses_compose_on_the_right() -> None:
    traj = random_trajectory(6, 3)
    T_bs = pose_from_xyzrpy(0.1, -0.2, 1.1, 0.01, 0.02, -1.57)
    sensor = traj.sensor_trajectory(T_bs)
    for k in range(len(traj)):
        np.testing.assert_allclose(sensor.poses_n44[k], traj.poses_n44[k] @ T_bs, atol=1e-12)
    with pytest.raises(GeometryError):
        traj.sensor_poses(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_pose_source_takes_seconds_for_the_sensor_model() -> None:
    traj = random_trajectory(6, 4)
    T_bs = pose_from_xyzrpy(0.0, 0.0, 1.1, 0.0, 0.0, 0.3)
    at = traj.pose_source(T_bs)
    t_s = (int(traj.times_us[2]) + 12_345) * 1e-6
    np.testing.assert_allclose(at(t_s), traj.pose_at(int(traj.times_us[2]) + 12_345) @ T_bs,
                               atol=1e-12)
    np.testing.assert_array_equal(traj.pose_source()(traj.times_us[3] * 1e-6),
                                  traj.poses_n44[3])


def test_validation() -> None:
    with pytest.raises(GeometryError):
        Trajectory(np.array([0, 0], dtype=np.int64), np.stack([np.eye(4)] * 2))
    with pytest.raises(GeometryError):
        Trajectory(np.array([0.0, 1.0]), np.stack([np.eye(4)] * 2))
    with pytest.raises(GeometryError):
        Trajectory(np.array([0, 1], dtype=np.int64), np.stack([np.eye(4)] * 3))


def utm_like_ground_truth(n: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """NED-like poses at UTM magnitudes (Oxford: northing ~5.7e6, easting ~6.2e5, down ~-110)."""
    t = np.linspace(0, 2 * np.pi, n)
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    for k, a in enumerate(t):
        poses[k] = pose_from_xyzrpy(5.7357e6 + 80 * np.cos(a), 6.2e5 + 50 * np.sin(a),
                                    -110.0 + 0.5 * np.sin(3 * a), 0.01 * np.sin(5 * a),
                                    0.02 * np.cos(4 * a), a + np.pi / 2)
    times = (1_547_215_350_181_028 + np.arange(n) * 50_000).astype(np.int64)
    return poses, times


def test_from_ground_truth_moves_a_utm_window_into_the_city() -> None:
    poses, times = utm_like_ground_truth()
    bounds = (-200.0, -150.0, 200.0, 150.0)
    traj = from_ground_truth(poses, times, bounds, start_s=1.0, duration_s=5.0)
    assert traj.times_us[0] == times[20] and traj.times_us[-1] == times[120]
    xy = traj.positions_n3[:, :2]
    assert xy.min() > -200 and xy[:, 0].max() < 200 and np.abs(xy[:, 1]).max() < 150
    assert traj.positions_n3[:, 2].min() == 0.0
    # relative motion is kept exactly (in float64), the frames flipped to z-up / FLU
    window = poses[20:121]
    for i, j in ((0, 50), (10, 100)):
        rel_gt = FLIP_44 @ invert(window[i]) @ window[j] @ FLIP_44
        rel = invert(traj.poses_n44[i]) @ traj.poses_n44[j]
        np.testing.assert_allclose(rel, rel_gt, atol=1e-9)
    # NED "down" -110 is 110 m up: after the flip the body z axis points up
    assert np.all(traj.poses_n44[:, 2, 2] > 0.99)


def test_from_ground_truth_accepts_sgloc_rows_and_checks_the_size() -> None:
    poses, times = utm_like_ground_truth(50)
    rows = poses[:, :3, :].reshape(-1, 12)
    a = from_ground_truth(rows, times, (-200, -200, 200, 200), frame="zup")
    b = from_ground_truth(poses, times, (-200, -200, 200, 200), frame="zup")
    np.testing.assert_array_equal(a.poses_n44, b.poses_n44)
    with pytest.raises(ConfigError):
        from_ground_truth(poses, times, (-50, -50, 50, 50))
    with pytest.raises(ConfigError):
        from_ground_truth(poses, times, (-200, -200, 200, 200), frame="enu?")


def test_drape_puts_the_body_on_the_terrain() -> None:
    terrain = generate_terrain((-250.0, -250.0, 250.0, 250.0), 2.0, seed=1)
    poses, times = utm_like_ground_truth()
    traj = from_ground_truth(poses, times, terrain.extent_xy, terrain=terrain, body_height_m=0.3)
    xy = traj.positions_n3[:, :2]
    np.testing.assert_allclose(traj.positions_n3[:, 2], terrain.height(xy) + 0.3)
    # the attitude is tilted by the rotation that takes the world's up onto the ground normal
    flat_poses = from_ground_truth(poses, times, terrain.extent_xy).poses_n44
    R_tilt = traj.poses_n44[:, :3, :3] @ flat_poses[:, :3, :3].transpose(0, 2, 1)
    np.testing.assert_allclose(R_tilt[:, :, 2], terrain.normal(xy), atol=1e-12)
    assert np.abs(R_tilt[:, 2, :2] + R_tilt[:, :2, 2]).max() < 1e-12  # no twist about z
    level = Terrain(np.zeros((3, 3)), (-1000.0, -1000.0), 1000.0)
    kept = drape_on_terrain(Trajectory(traj.times_us, flat_poses), level, 0.0)
    np.testing.assert_allclose(kept.poses_n44[:, :3, :3], flat_poses[:, :3, :3], atol=1e-12)


@pytest.mark.shared_data
def test_real_nclt_window_fits_a_city(shared_ground_truth) -> None:
    path = shared_ground_truth / "NCLT" / "2012-01-22" / "velodyne_left_False.h5"
    with h5py.File(path, "r") as f:
        rows = f["poses"][:2000].astype(np.float64)
        times = f["valid_timestamps"][:2000].astype(np.int64)
    terrain = generate_terrain((-300.0, -300.0, 300.0, 300.0), 2.0, seed=2)
    traj = from_ground_truth(rows, times, terrain.extent_xy, start_s=10.0, duration_s=120.0,
                             terrain=terrain)
    assert 500 < len(traj) < 700  # ~5 Hz
    assert np.all(np.diff(traj.times_us) > 0)
    assert np.abs(traj.positions_n3[:, :2]).max() < 300
    R = traj.poses_n44[:, :3, :3]
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-9
    steps = np.linalg.norm(np.diff(traj.positions_n3[:, :2], axis=0), axis=1)
    assert np.median(steps) < 0.5  # a Segway at ~1.4 m/s, 0.2 s apart


@pytest.mark.shared_data
def test_physics_platform_follows_a_real_nclt_track(shared_ground_truth) -> None:
    path = shared_ground_truth / "NCLT" / "2012-01-22" / "velodyne_left_False.h5"
    with h5py.File(path, "r") as f:
        rows = f["poses"][:2000].astype(np.float64)
        times = f["valid_timestamps"][:2000].astype(np.int64)
    terrain = generate_terrain((-150.0, -150.0, 150.0, 150.0), 2.0, seed=2)
    gt = from_ground_truth(rows, times, terrain.extent_xy, start_s=200.0, duration_s=90.0,
                           terrain=terrain)
    driven = follow_trajectory(gt, terrain, platform_preset("segway"), record_hz=10)
    assert driven.times_us[0] == gt.times_us[0]
    to_gt = np.linalg.norm(driven.positions_n3[:, None, :2] - gt.positions_n3[None, :, :2],
                           axis=2)
    assert to_gt.min(axis=1).max() < 0.5  # the driven poses lie on the real track
    assert to_gt.min(axis=0).max() < 1.0  # and the real track is driven all along
