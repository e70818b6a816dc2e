"""The LiDAR sensor model: beam tables, noise, drop, intensity, ground truth, motion."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from leader.errors import ConfigError
from leader.geometry.se3 import interpolate_pose, pose_from_xyzrpy, random_pose
from synth.sensor.model import (
    BeamTable,
    SensorModel,
    SensorParams,
    column_arrays,
    interpolate_poses,
    points_from_columns,
)
from synth.sensor.raycast import make_backend
from synth.world.city import City, generate_city, preset
from synth.world.scene import CityObject, Scene, Semantic

HDL32E_NOTES = [-30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33, -25.33, -4.00,
                -24.00, -2.67, -22.67, -1.33, -21.33, 0.00, -20.00, 1.33, -18.67, 2.67, -17.33,
                4.00, -16.00, 5.33, -14.67, 6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67]


def ring_scene(radius: float = 10.0, reflectivities: tuple = tuple(0.1 * np.arange(1, 9))
               ) -> Scene:
    """Eight walls around the origin, one per 45 degree sector, with their own materials."""
    objs = []
    half_w = radius * np.tan(np.radians(22.5)) + 0.5
    for k, refl in enumerate(reflectivities):
        th = k * np.pi / 4
        box = trimesh.creation.box(extents=[1.0, 2 * half_w, 60.0])
        box.apply_transform(trimesh.transformations.rotation_matrix(th, [0, 0, 1]))
        box.apply_translation([(radius + 0.5) * np.cos(th), (radius + 0.5) * np.sin(th), 0.0])
        objs.append(CityObject(f"wall{k}", Semantic.WALL, float(refl), box))
    return Scene.from_objects(objs)


@pytest.fixture(scope="module")
def ring() -> Scene:
    return ring_scene()


@pytest.fixture(scope="module")
def city() -> City:
    return generate_city(preset("tiny"), 0)


@pytest.fixture(scope="module")
def city_backend(city: City):
    return make_backend("open3d", city.scene())


def street_pose(city: City, edge: int = 3, s: float = 0.4, yaw: float = 0.3) -> np.ndarray:
    e = city.roads.edges[edge]
    xy = e.centerline_p2[0] + s * (e.centerline_p2[-1] - e.centerline_p2[0])
    z = city.terrain.mesh_height(xy[None])[0] + 1.8
    return pose_from_xyzrpy(xy[0], xy[1], z, 0.0, 0.0, yaw)


def sector(points_n3: np.ndarray) -> np.ndarray:
    return np.round(np.mod(np.arctan2(points_n3[:, 1], points_n3[:, 0]), 2 * np.pi)
                    / (np.pi / 4)).astype(int) % 8


# ----------------------------------------------------------------------------- tables


def test_hdl32e_table_matches_the_datasheet() -> None:
    t = BeamTable.load("hdl32e")
    assert t.n_lasers == 32 and t.columns == 2170 and t.rate_hz == 10.0
    assert np.array_equal(t.elevation_deg_l, HDL32E_NOTES)
    assert np.allclose(np.sort(t.elevation_deg_l), np.linspace(-92 / 3, 32 / 3, 32), atol=0.006)
    assert (t.min_range, t.max_range, t.rotation) == (1.0, 100.0, "cw")
    assert np.allclose(np.diff(t.firing_offset_s_l), 1.152e-6)


def test_vlp16_table_is_just_another_file() -> None:
    t = BeamTable.load("vlp16")
    assert t.n_lasers == 16
    assert np.array_equal(np.sort(t.elevation_deg_l), np.arange(-15.0, 16.0, 2.0))
    model = SensorModel(t)
    scan = model.scan(make_backend("open3d", ring_scene()), np.eye(4), 0.0,
                      np.random.default_rng(0))
    assert model.n_rays == 16 * 1800
    assert set(np.unique(scan.laser_id_n)) == set(range(16))


def test_directions_follow_the_table() -> None:
    model = SensorModel("hdl32e")
    d = model.dirs_local_cl3
    assert d.shape == (2170, 32, 3)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0)
    assert np.allclose(np.degrees(np.arcsin(d[..., 2])), model.table.elevation_deg_l[None, :])
    az = np.arctan2(d[:, 0, 1], d[:, 0, 0])
    step = np.mod(np.diff(az), 2 * np.pi)
    assert np.allclose(step, 2 * np.pi - 2 * np.pi / 2170)  # clockwise: azimuth decreases
    assert len(np.unique(np.round(az, 9))) == 2170


def test_the_sensor_fires_each_laser_at_its_own_azimuth() -> None:
    model = SensorModel("hdl32e")
    d = model.dirs_local_cl3
    az = np.arctan2(d[..., 1], d[..., 0])
    turned = np.mod(az[:, 0, None] - az + np.pi, 2 * np.pi) - np.pi  # clockwise: decreasing
    expected = 2 * np.pi * 10.0 * np.arange(32) * 1.152e-6
    assert np.allclose(turned, expected[None, :], atol=1e-12)
    assert np.isclose(np.degrees(expected[-1]), 0.1285, atol=1e-4)  # ~0.13 deg at 10 Hz


def test_a_new_table_file_needs_no_code(tmp_path: Path) -> None:
    table = {"name": "toy-4", "elevation_deg": [-10.0, -5.0, 0.0, 5.0], "firing_interval_us": 2,
             "columns_per_revolution": 360, "rate_hz": 20.0, "min_range_m": 0.5,
             "max_range_m": 50.0, "rotation": "ccw"}
    path = tmp_path / "toy.json"
    path.write_text(json.dumps(table))
    model = SensorModel(BeamTable.load(path))
    scan = model.scan(make_backend("open3d", ring_scene()), np.eye(4), 0.0,
                      np.random.default_rng(0))
    assert model.n_rays == 4 * 360 and scan.laser_id_n.max() == 3
    assert np.isclose(model.period, 0.05)
    del table["min_range_m"]
    path.write_text(json.dumps(table))
    with pytest.raises(ConfigError, match="min_range_m"):
        BeamTable.load(path)
    with pytest.raises(ConfigError):
        BeamTable.load("no-such-sensor")


def test_sensor_params_are_validated() -> None:
    with pytest.raises(ConfigError):
        SensorParams(reference="middle")
    with pytest.raises(ConfigError):
        SensorParams(drop_probability=1.5)
    with pytest.raises(ConfigError):
        SensorParams(pose_knots=1)


# ----------------------------------------------------------------------------- noise and drop


@pytest.mark.parametrize(("sigma", "drop"), [(0.02, 0.05), (0.05, 0.01)])
def test_noise_and_drop_match_their_parameters(ring: Scene, sigma: float, drop: float) -> None:
    model = SensorModel("hdl32e", SensorParams(range_noise_sigma=sigma, drop_probability=drop,
                                               low_return_drop=0.0))
    backend = make_backend("open3d", ring)
    scan = model.scan(backend, np.eye(4), 0.0, np.random.default_rng(1))
    n_hits = int(np.isfinite(backend.cast(np.zeros(3), model.dirs_local_r3, 100.0).range_n).sum())
    assert n_hits == model.n_rays  # the ring surrounds the sensor
    measured_drop = 1.0 - scan.n_points / n_hits
    assert abs(measured_drop - drop) < 0.01
    err = scan.range_n - scan.true_range_n
    assert abs(err.std() - sigma) < 0.05 * sigma
    assert abs(err.mean()) < 0.1 * sigma


def test_weak_returns_drop_more(ring: Scene) -> None:
    params = SensorParams(drop_probability=0.01, low_return_drop=0.6, low_return_threshold=0.3)
    model = SensorModel("hdl32e", params)
    backend = make_backend("open3d", ring)
    hits = backend.cast(np.zeros(3), model.dirs_local_r3, 100.0)
    refl = ring.reflectivity_f[hits.tri_id_n]
    strength = refl * np.abs(hits.cos_n) / (1 + (hits.range_n / params.falloff_range) ** 2)
    expected = model.expected_drop_probability(strength)
    scan = model.scan(backend, np.eye(4), 0.0, np.random.default_rng(2))
    kept = np.zeros(model.n_rays, bool)
    kept[scan.ray_index_n] = True
    assert abs((1 - kept.mean()) - expected.mean()) < 0.01
    drop_by_wall = [1 - kept[sector(model.dirs_local_r3) == k].mean() for k in range(8)]
    assert drop_by_wall[0] > drop_by_wall[7] + 0.2  # reflectivity 0.1 vs 0.8


# ----------------------------------------------------------------------------- intensity


def test_intensity_follows_reflectivity_and_distance() -> None:
    model = SensorModel("hdl32e", SensorParams(low_return_drop=0.0))
    means = {}
    for radius in (8.0, 25.0):
        scan = model.scan(make_backend("open3d", ring_scene(radius)), np.eye(4), 0.0,
                          np.random.default_rng(3))
        assert scan.intensity_n.dtype == np.uint8
        sec = sector(scan.points_n3)
        means[radius] = np.array([scan.intensity_n[sec == k].mean() for k in range(8)])
        assert np.all(np.diff(means[radius]) > 0), means[radius]  # brighter material, brighter
    assert np.all(means[25.0] < means[8.0])  # farther, darker
    assert means[8.0].max() > 100 and means[25.0].min() > 2


def test_intensity_falls_with_incidence(city: City, city_backend) -> None:
    scan = SensorModel("hdl32e").scan(city_backend, street_pose(city), 0.0,
                                      np.random.default_rng(4))
    road = (scan.semantic_n == Semantic.ROAD) & (scan.true_range_n < 30)
    near = road & (scan.true_range_n < 6)  # steep beams onto the road
    far = road & (scan.true_range_n > 15)  # grazing beams
    assert scan.intensity_n[near].mean() > scan.intensity_n[far].mean()


# ----------------------------------------------------------------------------- determinism


def test_scans_are_deterministic(city: City, city_backend) -> None:
    model = SensorModel("hdl32e")
    T = street_pose(city)
    a = model.scan(city_backend, T, 0.0, np.random.default_rng(5))
    b = model.scan(city_backend, T, 0.0, np.random.default_rng(5))
    for name in ("points_n3", "intensity_n", "laser_id_n", "column_n", "time_offset_n",
                 "hit_world_n3", "semantic_n", "object_id_n", "range_n", "ray_index_n"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    c = model.scan(city_backend, T, 0.0, np.random.default_rng(6))
    assert not np.array_equal(a.range_n[:100], c.range_n[:100])


# ----------------------------------------------------------------------------- ground truth


def test_points_and_ground_truth_are_consistent(city: City, city_backend) -> None:
    model = SensorModel("hdl32e", SensorParams(beam_origin=(0.0, 0.0, -0.090805)))
    T = street_pose(city)
    scan = model.scan(city_backend, T, 0.0, np.random.default_rng(7))
    d = scan.ray_dirs_local_r3[scan.ray_index_n]
    assert np.allclose(scan.points_n3, scan.beam_origin_3 + scan.range_n[:, None] * d)
    assert np.all((scan.true_range_n >= 1.0) & (scan.true_range_n <= 100.0))
    p_true = scan.beam_origin_3 + scan.true_range_n[:, None] * d
    assert np.allclose(p_true @ T[:3, :3].T + T[:3, 3], scan.hit_world_n3, atol=1e-9)
    scene = city_backend.scene
    n = scene.normals_f3[scan.tri_id_n]
    plane = np.abs(np.einsum("ij,ij->i", n, scan.hit_world_n3) - scene.plane_d_f[scan.tri_id_n])
    assert plane.max() < 1e-4  # noise-free hits lie on the mesh
    assert np.array_equal(scan.semantic_n, scene.semantic_f[scan.tri_id_n])
    assert np.array_equal(scan.object_id_n, scene.object_id_f[scan.tri_id_n])


def test_static_surfaces_coincide_across_poses(city: City, city_backend) -> None:
    """Static points of two scans at different poses, mapped to the world, lie on the same
    surfaces within 3 sigma; re-casting scan A's true points from pose B finds them exactly."""
    sigma = 0.02
    model = SensorModel("hdl32e", SensorParams(range_noise_sigma=sigma))
    scene = city_backend.scene
    T_a, T_b = street_pose(city, s=0.35, yaw=0.2), street_pose(city, s=0.55, yaw=1.1)
    scans = [model.scan(city_backend, T, 0.0, np.random.default_rng(k))
             for k, T in enumerate((T_a, T_b))]
    for T, scan in zip((T_a, T_b), scans, strict=True):
        static = scene.object_static_o[scan.object_id_n]
        world = scan.points_n3 @ T[:3, :3].T + T[:3, 3]
        n = scene.normals_f3[scan.tri_id_n]
        off = np.abs(np.einsum("ij,ij->i", n, world) - scene.plane_d_f[scan.tri_id_n])
        assert np.mean(off[static] <= 3 * sigma) > 0.995
    a = scans[0]
    static = np.flatnonzero(scene.object_static_o[a.object_id_n])
    target = a.hit_world_n3[static]
    o_b = T_b[:3, 3]
    hits = city_backend.cast(o_b, target - o_b, 200.0)
    seen = hits.tri_id_n == a.tri_id_n[static]
    assert seen.mean() > 0.3  # much of what A sees, B sees too
    u = (target - o_b) / np.linalg.norm(target - o_b, axis=1, keepdims=True)
    p_b = o_b + hits.range_n[seen, None] * u[seen]
    assert np.abs(p_b - target[seen]).max() < 1e-4
    # ... and B's own noisy points on those triangles lie within 3 sigma of them
    b = scans[1]
    shared = np.isin(b.tri_id_n, a.tri_id_n[static][seen])
    world_b = b.points_n3[shared] @ T_b[:3, :3].T + T_b[:3, 3]
    n = scene.normals_f3[b.tri_id_n[shared]]
    off = np.abs(np.einsum("ij,ij->i", n, world_b) - scene.plane_d_f[b.tri_id_n[shared]])
    assert shared.sum() > 1000 and np.mean(off <= 3 * sigma) > 0.995


# ----------------------------------------------------------------------------- motion


def test_motion_distortion(city: City, city_backend) -> None:
    T0 = street_pose(city, yaw=0.0)
    T1 = T0.copy()
    T1[:3, :3] = pose_from_xyzrpy(0, 0, 0, 0, 0, np.radians(5.0))[:3, :3] @ T0[:3, :3]
    T1[:3, 3] += T0[:3, :3] @ [1.5, 0.0, 0.0]  # 15 m/s for one revolution
    model = SensorModel("hdl32e", SensorParams(range_noise_sigma=0.01))
    scan = model.scan(city_backend, (T0, T1), 2.0, np.random.default_rng(8))
    assert np.allclose(scan.column_poses_c44[0], T0)
    assert np.allclose(scan.column_poses_c44[-1], interpolate_pose(T0, T1, 2169 / 2170))
    assert scan.t_ref == 2.0 and np.allclose(scan.T_ref_44, T0)
    # each point, mapped with its own column's pose, is the true hit plus noise
    assert np.abs(scan.world_points() - scan.hit_world_n3).max() < 6 * 0.01
    # mapped with the one scan pose it is not: that is the distortion
    naive = scan.points_n3 @ T0[:3, :3].T + T0[:3, 3]
    late = scan.column_n > 1600
    assert np.median(np.linalg.norm(naive - scan.hit_world_n3, axis=1)[late]) > 0.5
    fired = model.column_time_c[scan.column_n] + model.table.firing_offset_s_l[scan.laser_id_n]
    assert np.allclose(scan.time_offset_n, fired) and scan.time_offset_n.max() < 0.1
    deskewed = scan.deskewed_points() @ T0[:3, :3].T + T0[:3, 3]
    assert np.allclose(deskewed, scan.world_points())
    end = SensorModel("hdl32e", SensorParams(reference="end")).scan(
        city_backend, (T0, T1), 2.0, np.random.default_rng(8))
    assert np.isclose(end.t_ref, 2.1) and np.allclose(end.T_ref_44, T1)


def test_callable_poses_are_interpolated_accurately(city: City) -> None:
    T0 = street_pose(city)

    def pose_at(t: float) -> np.ndarray:  # a car driving a 20 m radius circle at 10 m/s
        yaw = 0.5 * t
        local = pose_from_xyzrpy(20 * np.sin(yaw), 20 * (1 - np.cos(yaw)), 0, 0, 0, yaw)
        return T0 @ local

    exact = SensorModel("hdl32e", SensorParams(pose_knots=0)).column_poses(pose_at, 3.0)
    for n_knots in (16, 32):
        knots = SensorModel("hdl32e", SensorParams(pose_knots=n_knots)).column_poses(pose_at, 3.0)
        chord = 10.0 * 0.1 / (n_knots - 1)
        sagitta = chord**2 / (8 * 20.0)  # linear translation between knots on the circle
        assert np.abs(knots - exact).max() < 1.2 * sagitta


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_interpolate_poses_matches_se3(seed: int, alpha: float) -> None:
    rng = np.random.default_rng(seed)
    A, B = random_pose(rng), random_pose(rng)
    got = interpolate_poses(np.array([0.0, 1.0]), np.stack([A, B]), np.array([alpha]))[0]
    assert np.allclose(got, interpolate_pose(A, B, alpha), atol=1e-9)


# ----------------------------------------------------------------------------- column arrays


@pytest.mark.parametrize("order", ["laser_id", "elevation"])
def test_column_arrays_round_trip(city: City, city_backend, order: str) -> None:
    model = SensorModel("hdl32e")
    scan = model.scan(city_backend, street_pose(city), 5.0, np.random.default_rng(9))
    cols = column_arrays(scan, model, order=order)
    assert cols.ranges_lc.shape == (32, 2170) and cols.intensity_lc.dtype == np.uint8
    assert np.all(np.diff(cols.timestamp_c) > 0) and np.isclose(cols.timestamp_c[0], 5.0)
    if order == "elevation":
        assert np.all(np.diff(cols.elevation_l) > 0)
    assert (cols.ranges_lc > 0).sum() == scan.n_points
    pts = points_from_columns(cols)
    row_of_laser = np.argsort(cols.laser_id_l)
    key = row_of_laser[scan.laser_id_n] * 2170 + scan.column_n
    assert np.allclose(pts, scan.points_n3[np.argsort(key)], atol=1e-9)


def test_compiled_returns_equal_the_numpy_formulas(ring: Scene) -> None:
    """The compiled per-ray loop applies steps 5-6 of the module docstring exactly."""
    from synth.sensor.kernels import returns_kernel

    p = SensorParams(drop_probability=0.02, low_return_drop=0.6, low_return_threshold=0.3,
                     min_range=3.0)
    model = SensorModel("hdl32e", p)
    hits = make_backend("open3d", ring).cast(np.zeros(3), model.dirs_local_r3, 100.0)
    n = len(hits.range_n)
    uniform = np.random.default_rng(8).random((2, n), dtype=np.float32)
    out = (np.empty(n, np.int64), np.empty(n, np.int64), np.empty(n), np.empty(n, np.uint8))
    m = returns_kernel(hits.range_n, hits.tri_id_n, hits.cos_n, ring.reflectivity_f, 3.0, 100.0,
                       1 / p.falloff_range, p.drop_probability, p.low_return_drop,
                       1 / p.low_return_threshold, p.intensity_noise * np.sqrt(12.0),
                       255.0 * p.intensity_gain, uniform, *out)
    r = hits.range_n
    strength = ring.reflectivity_f[hits.tri_id_n] * np.abs(hits.cos_n) / (
        1 + (r / p.falloff_range) ** 2)
    keep = (r >= 3.0) & (r <= 100.0) & (uniform[0] >= model.expected_drop_probability(strength))
    level = np.rint((uniform[1] - 0.5) * p.intensity_noise * np.sqrt(12.0) + 255.0 * strength)
    assert 0 < m < n and np.array_equal(out[0][:m], np.flatnonzero(keep))
    assert np.array_equal(out[1][:m], hits.tri_id_n[keep])
    assert np.array_equal(out[2][:m], r[keep])
    assert np.array_equal(out[3][:m], np.clip(level, 0, 255)[keep].astype(np.uint8))
