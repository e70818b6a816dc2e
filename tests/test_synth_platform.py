"""The MuJoCo platform: path tracking, attitude from physics, ground contact, determinism."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from leader.errors import ConfigError
from leader.geometry.se3 import is_rotation, matrix_to_euler
from synth.motion.platform import (
    SpeedBump,
    _make_sim,
    bump_meshes,
    crop_terrain,
    follow_trajectory,
    platform_preset,
    simulate,
)
from synth.motion.routes import Path2D, blend_corners
from synth.motion.trajectory import Trajectory
from synth.world.terrain import Terrain, generate_terrain


@pytest.fixture(scope="module")
def bumpy() -> Terrain:
    return generate_terrain((-30.0, -30.0, 130.0, 80.0), 1.0, seed=5, bump_amplitude=0.15)


@pytest.fixture(scope="module")
def flat() -> Terrain:
    return Terrain(np.full((111, 161), 2.5), (-30.0, -30.0), 1.0)


def l_path(length_x: float, length_y: float, radius: float) -> Path2D:
    xy = np.array([[0.0, 0.0], [length_x, 0.0], [length_x, length_y]])
    return blend_corners(xy, np.ones(3, dtype=bool), radius)


def euler_deg(traj: Trajectory) -> np.ndarray:
    return np.degrees(np.array([matrix_to_euler(T[:3, :3]) for T in traj.poses_n44]))


@pytest.fixture(scope="module")
def segway_run(bumpy: Terrain):
    path = l_path(50.0, 25.0, 1.5)
    return path, simulate(path, bumpy, platform_preset("segway"), seed=1, record_hz=100)


@pytest.fixture(scope="module")
def car_run(bumpy: Terrain):
    path = l_path(90.0, 40.0, 6.0)
    return path, simulate(path, bumpy, platform_preset("car"), seed=1, record_hz=20)


def check_trajectory_sane(traj: Trajectory, terrain: Terrain, band: tuple[float, float]) -> None:
    assert traj.times_us.dtype == np.int64 and np.all(np.diff(traj.times_us) > 0)
    R = traj.poses_n44[:, :3, :3]
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-9
    assert all(is_rotation(r) for r in R[:: max(len(R) // 50, 1)])
    np.testing.assert_array_equal(traj.poses_n44[:, 3], np.tile([0.0, 0.0, 0.0, 1.0],
                                                              (len(traj), 1)))
    height = traj.positions_n3[:, 2] - terrain.height(traj.positions_n3[:, :2])
    assert band[0] < height.min() and height.max() < band[1]


def test_segway_tracks_the_path_over_bumps(segway_run, bumpy: Terrain) -> None:
    path, res = segway_run
    traj = res.trajectory
    check_trajectory_sane(traj, bumpy, (0.15, 0.35))
    assert np.all(np.diff(traj.times_us) == 10_000)  # 100 Hz exactly
    assert path.lateral_error(traj.positions_n3[:, :2]).max() < 0.3
    assert np.linalg.norm(traj.positions_n3[-1, :2] - path.xy_m2[-1]) < 0.5
    assert 1.0 < np.median(res.speed_mps) < 2.0
    angles = euler_deg(traj)
    assert angles[:, 0].std() > 0.2 and angles[:, 1].std() > 0.2  # roll, pitch move
    assert np.abs(angles[:, :2]).max() < 15.0
    # the LiDAR on its mast sits 1.2-1.5 m above the ground
    sensor = traj.sensor_poses(platform_preset("segway").T_body_sensor_44)[:, :3, 3]
    above = sensor[:, 2] - bumpy.height(sensor[:, :2])
    assert above.min() > 1.2 and above.max() < 1.5


def test_car_tracks_the_path_at_speed(car_run, bumpy: Terrain) -> None:
    path, res = car_run
    traj = res.trajectory
    check_trajectory_sane(traj, bumpy, (0.2, 0.5))
    assert path.lateral_error(traj.positions_n3[:, :2]).max() < 0.6
    assert res.speed_mps.max() > 7.0
    assert np.linalg.norm(traj.positions_n3[-1, :2] - path.xy_m2[-1]) < 1.0
    angles = euler_deg(traj)
    assert angles[:, 0].std() > 0.1 and angles[:, 1].std() > 0.1


def test_level_on_flat_ground_without_vibration(flat: Terrain) -> None:
    path = l_path(25.0, 10.0, 1.5)
    plat = platform_preset("segway", vibration_torque_nm=(0.0, 0.0))
    traj = simulate(path, flat, plat, seed=0, record_hz=50).trajectory
    angles = np.abs(euler_deg(traj)[:, :2])
    assert angles[:, 0].max() < 1.0  # roll: only the lean in the corner
    assert angles[:, 1].max() < 2.5  # pitch: only accelerating and braking (rocking on casters)
    assert np.median(angles, axis=0).max() < 0.1
    z = traj.positions_n3[:, 2]
    assert z.max() - z.min() < 0.02
    car = simulate(l_path(60.0, 20.0, 6.0), flat, platform_preset("car"), seed=0,
                   record_hz=20).trajectory
    assert np.abs(euler_deg(car)[:, :2]).max() < 3.0


def test_same_seed_same_trajectory_other_seed_differs(bumpy: Terrain) -> None:
    path = l_path(12.0, 6.0, 1.5)
    plat = platform_preset("segway")
    a = simulate(path, bumpy, plat, seed=3, record_hz=50).trajectory
    b = simulate(path, bumpy, plat, seed=3, record_hz=50).trajectory
    c = simulate(path, bumpy, plat, seed=4, record_hz=50).trajectory
    np.testing.assert_array_equal(a.times_us, b.times_us)
    np.testing.assert_array_equal(a.poses_n44, b.poses_n44)
    n = min(len(a), len(c))
    assert np.abs(a.poses_n44[:n] - c.poses_n44[:n]).max() > 1e-4


def test_hfield_is_the_terrain_mesh(bumpy: Terrain) -> None:
    path = l_path(20.0, 10.0, 1.5)
    sim = _make_sim(path, bumpy, platform_preset("segway"), ())
    mujoco.mj_forward(sim.model, sim.data)
    ground = crop_terrain(bumpy, path.xy_m2, 30.0)
    rng = np.random.default_rng(0)
    x0, y0, x1, y1 = ground.extent_xy
    xy = np.stack([rng.uniform(x0 + 1, x1 - 1, 200), rng.uniform(y0 + 1, y1 - 1, 200)], 1)
    ground_id = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "ground")
    hits = []
    for p in xy:
        geom = np.array([-1], dtype=np.int32)
        dist = mujoco.mj_ray(sim.model, sim.data, np.array([p[0], p[1], 50.0]),
                             np.array([1e-9, 1e-9, -1.0]), None, 1, -1, geom)
        assert geom[0] == ground_id
        hits.append(50.0 - dist)
    span = float(np.ptp(ground.heights_hw))
    np.testing.assert_allclose(hits, bumpy.mesh_height(xy), atol=1e-6 * max(span, 1.0) + 1e-6)


def test_speed_bump_pitches_the_car(flat: Terrain) -> None:
    path = Path2D.from_points(np.stack([np.linspace(0.0, 50.0, 501), np.zeros(501)], 1))
    car = platform_preset("car", speed_mps=5.0)
    plain = simulate(path, flat, car, seed=0, record_hz=100).trajectory
    bump = SpeedBump(25.0, height_m=0.08, length_m=0.5, span_m=4.0)
    bumped = simulate(path, flat, car, seed=0, record_hz=100, bumps=(bump,)).trajectory
    n = min(len(plain), len(bumped))
    np.testing.assert_array_equal(plain.poses_n44[:50], bumped.poses_n44[:50])
    pitch_change = np.abs(euler_deg(bumped)[:n, 1] - euler_deg(plain)[:n, 1]).max()
    lift = np.abs(bumped.positions_n3[:n, 2] - plain.positions_n3[:n, 2]).max()
    assert pitch_change > 0.5 and 0.02 < lift < 0.08
    mesh = bump_meshes((bump,), path, flat)
    assert mesh.bounds[1, 2] == pytest.approx(2.5 + 0.08, abs=1e-3)


def test_record_rate_must_fit_the_timestep(flat: Terrain) -> None:
    path = Path2D.from_points(np.array([[0.0, 0.0], [5.0, 0.0]]))
    with pytest.raises(ConfigError):
        simulate(path, flat, platform_preset("segway"), record_hz=30.0)
    with pytest.raises(ConfigError):
        platform_preset("hovercraft")


def test_follow_trajectory_drives_a_given_track(bumpy: Terrain) -> None:
    t = np.linspace(0.0, 1.5 * np.pi, 300)
    xy = np.stack([40 + 12 * np.cos(t), 20 + 12 * np.sin(t)], 1)
    poses = np.repeat(np.eye(4)[None], len(t), axis=0)
    poses[:, :2, 3] = xy
    track = Trajectory(np.arange(len(t), dtype=np.int64) * 100_000 + 5, poses)
    driven = follow_trajectory(track, bumpy, platform_preset("segway"), record_hz=10)
    assert driven.times_us[0] == 5
    d = np.min(np.linalg.norm(driven.positions_n3[:, None, :2] - xy[None], axis=2), axis=1)
    assert d.max() < 0.4


@pytest.mark.slow
def test_segway_vibration_is_nclt_like(bumpy: Terrain) -> None:
    """5 Hz frame-to-frame roll/pitch steps of NCLT's body poses are ~0.8 / ~1.1 deg (std)."""
    xy = np.array([[0, 0], [90, 0], [90, 45], [0, 45], [0, 10]], dtype=float)
    path = blend_corners(xy, np.ones(len(xy), dtype=bool), 1.5)
    traj = simulate(path, bumpy, platform_preset("segway"), seed=2, record_hz=10).trajectory
    steps = np.diff(euler_deg(traj.resample(5.0))[:, :2], axis=0).std(axis=0)
    assert 0.4 < steps[0] < 1.6 and 0.5 < steps[1] < 2.2
