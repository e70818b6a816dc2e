"""Ground truth of generated datasets, checked through the files the loaders read.

NCLT layout: scan points mapped to the world by the written poses land on the surfaces the
simulator hit (within the range noise and the 5 mm quantisation), column by column when the
scans are motion-distorted. Oxford layout: png and bin agree, sensor poses from ins.csv and the
extrinsics files equal the exact ones at UTM magnitude.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from leader.data.formats import ground_truth_h5, nclt, oxford, pose_stats, timeline
from leader.data.sequence import sequence_frames, split_frames
from leader.data.specs import load_spec
from synth.motion.mounts import (
    VEHICLE_IN_BODY_XYZ,
    T_ned_city,
    compose,
    nclt_points,
    nclt_sensor_poses,
)
from synth.motion.trajectory import FLIP_44
from synth.output import generate as gen
from synth.output.npz import read_npz
from synth.output.presets import dataset_preset
from synth.output.sequences import TrajectorySource
from synth.sensor.model import SensorModel
from synth.sensor.raycast import make_backend
from synth.world.city import generate_city
from synth.world.city import preset as city_preset
from synth.world.scene import Scene, Semantic
from synth.world.seasons import make_season

SIGMA = 0.02  # SensorParams.range_noise_sigma of the presets
Q_NCLT = 0.0025 * np.sqrt(3)  # largest error of the 5 mm coordinate quantisation
STATIC = [Semantic.GROUND, Semantic.ROAD, Semantic.SIDEWALK, Semantic.BUILDING, Semantic.WALL,
          Semantic.POLE, Semantic.TRUNK]


def generated(tmp_path_factory, name: str, preset: str, frames: int, **options) -> Path:
    root = tmp_path_factory.mktemp(name)
    gen.generate(gen.make_config(preset, 0, max_frames=frames, **options), root,
                 progress=False)
    return root


def season_scene(preset_name: str, sequence: str) -> Scene:
    p = dataset_preset(preset_name)
    city = generate_city(city_preset(p.city, **p.city_overrides), 0)
    season = p.season_indices()[p.sequences.index(sequence)]
    return make_season(city, season, 0, p.season).scene()


def column_poses(preset_name: str, column_n: np.ndarray, t_us: int,
                 poses_at) -> np.ndarray:
    """Pose of every point's column as the sensor model defines it (poses at
    ``SensorParams.pose_knots`` knots of the revolution, interpolated per column), with
    ``poses_at(int us)`` reading the trajectory from the files."""
    p = dataset_preset(preset_name)
    model = SensorModel(p.beam(), p.sensor)
    poses_c44 = model.column_poses(lambda t: poses_at(np.array([t_us + round(t * 1e6)]))[0],
                                   0.0)
    return poses_c44[column_n]


def ray_errors(world_n3: np.ndarray, hit_n3: np.ndarray,
               origin_n3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Error of measured world points against the true hits: along the ray, across it."""
    u = hit_n3 - origin_n3
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    d = world_n3 - hit_n3
    along = np.einsum("ij,ij->i", d, u)
    return along, np.linalg.norm(d - along[:, None] * u, axis=1)


def apply(T_n44: np.ndarray, p_n3: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", T_n44[:, :3, :3], p_n3) + T_n44[:, :3, 3]


def check_noise(along: np.ndarray, bound: float) -> None:
    assert np.mean(np.abs(along) <= 3 * SIGMA + bound) > 0.995
    assert abs(along.mean()) < 1e-3 and abs(along.std() / SIGMA - 1) < 0.1


# ----------------------------------------------------------------------------- nclt
@pytest.fixture(scope="module")
def nclt_root(tmp_path_factory) -> Path:
    return generated(tmp_path_factory, "nclt", "nclt-tiny", 3, formats=("nclt", "native"))


def test_nclt_points_land_on_the_hit_surfaces_column_by_column(nclt_root: Path) -> None:
    spec = load_spec("synthetic-nclt")
    seq = "2030-04-15"
    gt = nclt.read_groundtruth_csv(spec.sequence_dir(nclt_root, seq) / f"groundtruth_{seq}.csv")
    frames = sequence_frames(spec, nclt_root, seq, require_all=True)
    at_frames = timeline.nearest_poses(gt.utimes, gt.poses, [f.timestamp for f in frames])[0]
    assert np.abs(at_frames - np.stack([f.pose_44 for f in frames])).max() < 1e-9
    _, stored = ground_truth_h5.read_sgloc_h5(spec.ground_truth_path(nclt_root, seq),
                                              orthonormalize=False)
    for f, T in zip(frames, stored, strict=True):  # the pose the scan was simulated with
        nat = read_npz(nclt_root / "native" / seq / "velodyne" / f"{f.timestamp}.npz")
        # the files are z down (NED-like world, FLIP S); the native truth is in the city frame
        assert np.array_equal(nclt_sensor_poses(nat["T_world_sensor_44"]), T)
        assert T[2, 2] > 0.99 and np.linalg.det(T[:3, :3]) > 0  # level and proper, z down
    for f in frames:
        scan = spec.read_scan(f.path)
        nat = read_npz(nclt_root / "native" / seq / "velodyne" / f"{f.timestamp}.npz")
        assert np.array_equal(scan.laser_id, nat["laser_id_n"])  # same points, same order
        np.testing.assert_allclose(scan.points, nclt_points(nat["points_n3"]), rtol=0,
                                   atol=0.0025 + 1e-9)  # 5 mm steps of the z-down frame
        T_col = column_poses("nclt-tiny", nat["column_n"], f.timestamp,
                             lambda t: timeline.interpolate_poses(gt.utimes, gt.poses, t))
        hit_n3 = nclt_points(nat["hit_world_n3"])  # the city's hits in the NED-like world
        along, across = ray_errors(apply(T_col, scan.points), hit_n3, T_col[:, :3, 3])
        assert across.max() < Q_NCLT + 1e-6
        check_noise(along, Q_NCLT)
        # one pose for the whole revolution would not do: the scan is motion-distorted
        T_ref = np.broadcast_to(f.pose_44, T_col.shape)
        _, across_ref = ray_errors(apply(T_ref, scan.points), hit_n3, T_col[:, :3, 3])
        assert across_ref.max() > 10 * Q_NCLT


def test_noise_free_hits_lie_on_the_mesh(nclt_root: Path) -> None:
    seq = "2030-07-15"
    scene = season_scene("nclt-tiny", seq)
    for path in sorted((nclt_root / "native" / seq / "velodyne").glob("*.npz"))[:2]:
        nat = read_npz(path)
        tri, hit = nat["tri_id_n"], nat["hit_world_n3"]
        plane = np.einsum("ij,ij->i", scene.normals_f3[tri], hit) - scene.plane_d_f[tri]
        assert np.abs(plane).max() < 1e-4
        a, b, c = (scene.vertices_v3[scene.faces_f3[tri, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        bary = [np.einsum("ij,ij->i", np.cross(q - p, hit - p), n) for p, q in
                ((a, b), (b, c), (c, a))]
        scale = np.linalg.norm(n, axis=1) * np.linalg.norm(b - a, axis=1)
        assert min((w / scale).min() for w in bary) > -1e-5  # inside the triangle
        assert np.array_equal(nat["semantic_n"], scene.semantic_f[tri])


def test_static_points_of_two_frames_coincide_with_the_world(tmp_path_factory) -> None:
    """Without motion distortion every point of a frame belongs to its written pose: cast the
    read points' rays from that pose into the season's scene; ranges agree within the noise."""
    root = generated(tmp_path_factory, "static", "nclt-tiny", 3, formats=("nclt", "native"),
                     distortion=False)
    spec = load_spec("synthetic-nclt")
    seq = "2030-01-15"
    backend = make_backend("open3d", season_scene("nclt-tiny", seq))
    frames = sequence_frames(spec, root, seq, require_all=True)[::2]
    assert len(frames) == 2 and np.linalg.norm(frames[1].pose_44[:3, 3] -
                                               frames[0].pose_44[:3, 3]) > 0.5
    for f in frames:
        nat = read_npz(root / "native" / seq / "velodyne" / f"{f.timestamp}.npz")
        static = np.isin(nat["semantic_n"], STATIC)
        assert static.mean() > 0.5
        for shift, expect_ok in ((0.0, True), (0.1, False)):  # a 10 cm pose error shows
            T = f.pose_44.copy()
            T[0, 3] += shift
            ned = spec.read_scan(f.path).points[static] @ T[:3, :3].T + T[:3, 3]
            world, origin = nclt_points(ned), nclt_points(T[:3, 3])  # NED-like -> city
            ray = world - origin
            r = np.linalg.norm(ray, axis=1)
            cast = backend.cast(origin, ray / r[:, None], unit=True).range_n
            ok = np.mean(np.abs(r - cast) <= 3 * SIGMA + Q_NCLT)
            # ~99.5 % agree (the rest: rays re-cast along a 5 mm-quantised direction that
            # graze an edge), ~86 % with the 10 cm error
            assert (ok > 0.99) == expect_ok, (shift, ok)


# ----------------------------------------------------------------------------- oxford
@pytest.fixture(scope="module")
def oxford_root(tmp_path_factory) -> Path:
    return generated(tmp_path_factory, "oxford", "oxford-tiny", 2,
                     formats=("oxford", "native"))


def test_oxford_png_and_bin_agree(oxford_root: Path) -> None:
    spec = load_spec("synthetic-oxford")
    for f in split_frames(spec, oxford_root, "train") + split_frames(spec, oxford_root, "test"):
        for lidar in ("velodyne_left", "velodyne_right"):
            path = f.path.parent.parent / lidar / f.path.name
            b = oxford.read_velodyne_bin(path)
            raw = oxford.read_velodyne_png(path.with_suffix(".png"))
            # each laser at its firing time's azimuth (the SDK's column azimuth is up to
            # 0.26 deg off at 20 Hz: the bin holds the points where the lasers fired)
            p = oxford.png_to_points(raw.ranges, raw.intensities, raw.azimuths,
                                     head_rate_hz=dataset_preset("oxford-tiny").sensor.rate_hz)
            assert len(p.points) == len(b.points) > 20_000
            dist, idx = cKDTree(b.points).query(p.points)
            assert dist.max() <= 1e-3 + 1e-5  # half the 2 mm range step (+ float32)
            assert np.array_equal(b.intensity[idx], p.intensity.astype(np.float32))
            assert np.all(np.diff(raw.timestamps) > 0) and raw.timestamps[0] == f.timestamp


def test_oxford_sensor_poses_from_ins_and_extrinsics_are_exact(oxford_root: Path) -> None:
    spec = load_spec("synthetic-oxford")
    T_ins = oxford.read_extrinsics(oxford.extrinsics_path(oxford_root, "ins"))
    train = []
    for seq in dataset_preset("oxford-tiny").sequences:
        ins = oxford.read_ins_csv(oxford.ins_path(oxford_root, seq))
        assert ins.poses[:, 0, 3].min() > 5.7e6  # absolute UTM northing
        ts, h5 = ground_truth_h5.read_sgloc_h5(spec.ground_truth_path(oxford_root, seq))
        poses = read_npz(oxford_root / "native" / seq / "poses.npz")
        for lidar in ("velodyne_left", "velodyne_right"):
            T_l = oxford.read_extrinsics(oxford.extrinsics_path(oxford_root, lidar))
            got = oxford.sensor_poses_at(ins, ts, lidar, T_ins=T_ins, T_sensor=T_l)
            exact = compose(compose(T_ned_city(), poses[f"T_world_{lidar}_n44"]), FLIP_44)
            assert np.abs(got[:, :3, 3] - exact[:, :3, 3]).max() < 1e-6
            assert np.abs(got[:, :3, :3] - exact[:, :3, :3]).max() < 1e-9
            if lidar == "velodyne_left":
                assert np.abs(h5 - exact).max() < 1e-6
                _, stored = ground_truth_h5.read_sgloc_h5(spec.ground_truth_path(
                    oxford_root, seq), orthonormalize=False)
                assert np.array_equal(stored, exact)  # bit for bit
        qe_ts, qe = ground_truth_h5.read_qeoxford_h5(spec.ground_truth_path(
            oxford_root, seq).parent / ground_truth_h5.QEOXFORD_FILENAME)
        assert np.array_equal(qe_ts, ts) and np.abs(qe[:, :3, 3] - h5[:, :3, 3]).max() <= 0.5
        if seq in dataset_preset("oxford-tiny").train:
            train.append(h5)
    stats = pose_stats.read_pose_stats(spec.pose_stats_path(oxford_root))
    np.testing.assert_allclose(stats.mean, np.concatenate(train)[:, :3, 3].mean(0), rtol=1e-15)


def test_oxford_points_land_on_the_hit_surfaces(oxford_root: Path) -> None:
    """Per column: INS pose at the column's time (ins.csv) * inv(ins) * lidar @ bin point."""
    seq = dataset_preset("oxford-tiny").test[0]
    ins = oxford.read_ins_csv(oxford.ins_path(oxford_root, seq))
    stamps, _ = oxford.read_timestamps(oxford.timestamps_path(oxford_root, seq,
                                                              "velodyne_right"))
    for lidar in ("velodyne_left", "velodyne_right"):
        for t in stamps:
            b = oxford.read_velodyne_bin(oxford.velodyne_scan_path(oxford_root, seq, t,
                                                                   sensor=lidar))
            nat = read_npz(oxford_root / "native" / seq / lidar / f"{t}.npz")
            T_col = column_poses("oxford-tiny", nat["column_n"], t,
                                 lambda q, s=lidar: oxford.sensor_poses_at(ins, q, s))
            hit = nat["hit_world_n3"] @ T_ned_city()[:3, :3].T + T_ned_city()[:3, 3]
            origin = apply(T_col, np.tile(oxford.PNG_RAY_ORIGIN, (len(hit), 1)))
            along, across = ray_errors(apply(T_col, b.points), hit, origin)
            assert across.max() < 3e-5  # float32 coordinates of the .bin
            check_noise(along, 1e-5)


# ----------------------------------------------------------------------------- real tracks
REAL = {"nclt-tiny": ("NCLT/2012-01-22", "body"),
        "oxford-tiny": ("QEOxford/2019-01-11-14-02-26-radar-oxford-10k", "velodyne_left")}


def body_xy(real_n44: np.ndarray, frame: str) -> np.ndarray:
    """XY of the platform body for real NED poses (for Oxford lidar poses: through the
    vehicle frame, whose origin is VEHICLE_IN_BODY_XYZ ahead of the body's)."""
    if frame == "body":
        return real_n44[:, :2, 3]
    vehicle = real_n44 @ np.linalg.inv(oxford.extrinsic_pose("velodyne_left"))
    forward = vehicle[:, :3, 0]  # FRD x, in the NED world: the same line as FLU x
    return vehicle[:, :2, 3] - VEHICLE_IN_BODY_XYZ[0] * forward[:, :2]


@pytest.mark.parametrize("preset", sorted(REAL))
def test_a_real_trajectory_is_replayed_in_the_city(tmp_path_factory, fixtures_dir,
                                                   preset: str) -> None:
    folder, frame = REAL[preset]
    source = fixtures_dir / "sgloc" / folder / "velodyne_left_False.h5"
    p = dataset_preset(preset)
    root = generated(tmp_path_factory, "replay", preset, 3,
                     trajectory=TrajectorySource(str(source), frame=frame))
    ts, real = ground_truth_h5.read_sgloc_h5(source)
    period = round(1e6 / p.frame_rate_hz)
    want = timeline.interpolate_poses(ts, real, ts[0] + period * np.arange(3))
    spec = p.load_spec()
    city = generate_city(city_preset(p.city), 0)
    for seq in p.sequences:
        body = read_npz(root / "trajectories" / f"{seq}.npz")
        gt_ts, gt = ground_truth_h5.read_sgloc_h5(spec.ground_truth_path(root, seq))
        if frame == "body":  # NCLT files: back from the NED-like world to the city frame
            gt = nclt_sensor_poses(gt)
        assert np.all(np.diff(body["times_us"]) == 10_000)  # resampled to 100 Hz
        xy = body["poses"][np.searchsorted(body["times_us"], gt_ts), :2, 3]
        assert city.roads.clearance(xy[:1])[0] < 5.0  # placed on a road
        # (Oxford: leaning onto the terrain turns the 1.6 m lever to the body a little)
        np.testing.assert_allclose(np.linalg.norm(np.diff(xy, axis=0), axis=1),
                                   np.linalg.norm(np.diff(body_xy(want, frame), axis=0),
                                                  axis=1), atol=1e-5 if frame == "body" else 5e-4)
        # the written sensor attitude is the real one (up to leaning onto the terrain)
        R_real = want[:, :3, :3] if frame == "velodyne_left" else \
            FLIP_44[:3, :3] @ want[:, :3, :3] @ FLIP_44[:3, :3]
        if frame == "body":  # NCLT: the sensor is mounted level on the body
            R_real = R_real @ p.mounts[0].T_body_sensor_44[:3, :3]
        cos = (np.einsum("nij,nij->n", R_real, gt[:, :3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 5.0
