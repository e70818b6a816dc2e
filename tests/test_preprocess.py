"""preprocess_scan end to end on synthetic scans, and the scene-coordinate targets."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from test_geometry_scans import synthetic_scan

from leader.config import ProjectionConfig, from_dict, to_dict
from leader.errors import ConfigError, GeometryError
from leader.geometry.cylindrical import project
from leader.geometry.se3 import (
    axis_angle_to_matrix,
    invert,
    make_pose,
    pose_from_xyzrpy,
    rot_z,
    transform,
)
from leader.geometry.voxelize import voxelize
from leader.preprocess import (
    PreprocessConfig,
    filter_range,
    preprocess_scan,
    preprocess_turns,
    scan_features,
    scene_coordinate_targets,
)
from tests import scenes

L = ProjectionConfig().azimuth_bins
TILT = axis_angle_to_matrix([0.3, -0.9, 0.0] / np.linalg.norm([0.3, -0.9, 0.0]), 0.15)


def _raw_scan(seed: int, R_tilt=TILT, **kwargs) -> np.ndarray:
    scan = synthetic_scan(seed, R_tilt_33=R_tilt, **kwargs)
    return np.column_stack([scan.points_n3, scan.intensity_n])


def _with_out_of_range_points(raw: np.ndarray) -> np.ndarray:
    extra = np.array([[0.3, 0.2, -0.1, 10.0], [1.0, 0.0, 0.0, 10.0], [150.0, 5.0, 2.0, 10.0]])
    return np.vstack([raw, extra])


def test_shapes_dtypes_and_index_conventions() -> None:
    raw = _with_out_of_range_points(_raw_scan(0))
    out = preprocess_scan(raw, PreprocessConfig())
    m = out.coords_m3.shape[0]
    assert out.coords_m3.dtype == np.int64 and out.coords_m3.shape == (m, 3)
    assert out.features_m3.dtype == np.float32 and out.features_m3.shape == (m, 3)
    assert out.points_m3.dtype == np.float64 and out.points_m3.shape == (m, 3)
    assert out.T_plane_44.dtype == np.float64 and out.T_plane_44.shape == (4, 4)
    assert out.rectified and out.n_ground > 0
    assert out.n_input == len(raw) and out.n_in_range == len(raw) - 3
    assert 1000 < m < out.n_in_range
    assert np.all((out.coords_m3[:, 0] >= 0) & (out.coords_m3[:, 0] < L))
    assert len(np.unique(out.coords_m3, axis=0)) == m
    assert np.all(np.diff(np.lexsort(out.coords_m3.T[::-1])) == 1)  # sorted by voxel key


def test_features_and_points_belong_to_the_kept_point() -> None:
    config = PreprocessConfig()
    raw = _raw_scan(1)
    out = preprocess_scan(raw, config)
    pts = out.points_m3
    np.testing.assert_allclose(out.features_m3[:, 0], np.hypot(pts[:, 0], pts[:, 1]), rtol=1e-6)
    np.testing.assert_allclose(out.features_m3[:, 1], pts[:, 2], rtol=1e-6, atol=1e-6)
    # the kept points are input points, in the rectified frame
    sensor = transform(invert(out.T_plane_44), pts)
    dist, rows = cKDTree(raw[:, :3]).query(sensor)
    assert dist.max() < 1e-9
    np.testing.assert_allclose(out.features_m3[:, 2], raw[rows, 3] / 255.0, rtol=1e-6)
    # their voxel is the one reported
    p = config.projection
    keys = np.floor(project(pts, p.scale) / p.voxel_size).astype(np.int64)
    keys[:, 0] %= p.azimuth_bins
    np.testing.assert_array_equal(keys, out.coords_m3)
    low = pts[:, 2][out.features_m3[:, 1] < 0.4]
    assert abs(np.median(low) - config.rectify.ground_z) < 0.05  # the ground height


def _shift_match(a, b, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of a and b with equal voxel after shifting a's azimuth by k bins."""
    shifted = a.coords_m3.copy()
    shifted[:, 0] = np.mod(shifted[:, 0] + k, L)
    key = lambda c: (c[:, 0] * 10_000 + c[:, 1]) * 10_000 + (c[:, 2] + 5_000)  # noqa: E731
    _, ia, ib = np.intersect1d(key(shifted), key(b.coords_m3), return_indices=True)
    return ia, ib


def _offset_scan(seed: int, tilt=None) -> np.ndarray:
    """A box-world scan whose rays are turned 0.37 of a column off the 1024-bin edges (the
    azimuth-offset trick of tests/scenes.py): range noise moves points along their ray only,
    so no point sits within rounding of an azimuth edge and a yaw by whole bins is exact for
    every seed, not only for lucky ones."""
    raw = scenes.scan(seed=seed, columns=1000, azimuth_offset=0.37 * 2 * math.pi / 1000,
                      max_range=60.0)
    if tilt is not None:
        raw[:, :3] = raw[:, :3] @ tilt.T
    return raw


def _check_yaw_invariance(config: PreprocessConfig, raw: np.ndarray, k: int) -> None:
    rotated = raw.copy()
    rotated[:, :3] = raw[:, :3] @ rot_z(k * 2 * math.pi / L).T
    a, b = preprocess_scan(raw, config), preprocess_scan(rotated, config)
    assert a.rectified == b.rectified and a.coords_m3.shape == b.coords_m3.shape
    ia, ib = _shift_match(a, b, k)
    assert len(ia) == a.coords_m3.shape[0]
    np.testing.assert_allclose(b.features_m3[ib], a.features_m3[ia], rtol=1e-6, atol=1e-6)


@settings(max_examples=8)
@given(seed=st.integers(0, 10_000), k=st.integers(-L + 1, L - 1))
def test_features_are_yaw_invariant_exactly_without_rectification(seed, k) -> None:
    """Yaw by whole bins: azimuth indices shift cyclically, features stay (any seed, any k)."""
    _check_yaw_invariance(PreprocessConfig(rectifier="none", phase_align=False),
                          _offset_scan(seed), k)


@settings(max_examples=6)
@given(seed=st.integers(0, 10_000), k=st.integers(-L + 1, L - 1))
def test_features_are_yaw_invariant_with_rectification(seed, k) -> None:
    """The same with Patchwork++ + RANSAC on a tilted scan: the fit in the scan's canonical
    frame (and the refit on all points) makes T_plane equivariant up to rounding, so voxels
    and features match."""
    config = PreprocessConfig(phase_align=False)
    raw = _offset_scan(seed, tilt=TILT)
    assert preprocess_scan(raw, config).rectified
    _check_yaw_invariance(config, raw, k)


@pytest.mark.parametrize("angle_deg", [1.0, 2.8125, 33.3, -117.77])
def test_phase_alignment_turns_any_yaw_into_a_grid_shift(angle_deg) -> None:
    """With phase alignment (the default) a turn by ANY angle moves the voxels by a whole
    number of 16-bin steps, features unchanged, and T_plane absorbs the rest of the turn."""
    config = PreprocessConfig()
    raw = _raw_scan(3)
    theta = math.radians(angle_deg)
    rotated = raw.copy()
    rotated[:, :3] = raw[:, :3] @ rot_z(theta).T
    a, b = preprocess_scan(raw, config), preprocess_scan(rotated, config)
    assert a.coords_m3.shape == b.coords_m3.shape
    # The rectified frames differ by a turn that is a whole number k of 16-bin steps.
    turn_44 = b.T_plane_44 @ make_pose(rot_z(theta), np.zeros(3)) @ np.linalg.inv(a.T_plane_44)
    k16 = math.atan2(turn_44[1, 0], turn_44[0, 0]) / (16 * 2 * math.pi / L)
    assert abs(k16 - round(k16)) < 1e-9, k16
    assert np.abs(turn_44[:3, 3]).max() < 1e-9
    ia, ib = _shift_match(a, b, 16 * round(k16))
    assert len(ia) == len(a.coords_m3)
    np.testing.assert_allclose(b.features_m3[ib], a.features_m3[ia], rtol=1e-6, atol=1e-6)
    # Control: without alignment the same turn re-grids the voxels.
    plain = PreprocessConfig(phase_align=False)
    c, d = preprocess_scan(raw, plain), preprocess_scan(rotated, plain)
    best = max(len(_shift_match(c, d, j)[0]) for j in range(-L // 2, L // 2, 16))
    assert best < 0.9 * len(c.coords_m3)


def test_deterministic_and_fallback() -> None:
    config = PreprocessConfig()
    raw = _raw_scan(4)
    a, b = preprocess_scan(raw, config), preprocess_scan(raw, config)
    for name in ("coords_m3", "features_m3", "points_m3", "T_plane_44"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    no_ground = preprocess_scan(_raw_scan(5, R_tilt=None, ground=False), config)
    assert not no_ground.rectified and no_ground.coords_m3.shape[0] > 0
    # No plane: only the phase alignment's turn about z remains (identity without it).
    T = no_ground.T_plane_44
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3)) and np.allclose(T[2, :3], [0, 0, 1])
    assert np.array_equal(T[:3, 3], np.zeros(3))
    plain = preprocess_scan(_raw_scan(5, R_tilt=None, ground=False),
                            PreprocessConfig(phase_align=False))
    assert np.array_equal(plain.T_plane_44, np.eye(4))


def test_mean_reduction_against_a_hand_computed_voxel() -> None:
    """Two points share voxel (azimuth 0, range 50, height 0) and one sits alone in azimuth
    bin 512 (s = 1024 * 0.2 / 2 pi: atan2 = 0.001 and 0.00197 rad -> s * a / 0.2 = 0.16 and
    0.32, bin 0; atan2 = -pi + 0.005 -> -511.2, bin 512; r_xy 10.05, 10.15 -> bin 50;
    z 0.05, 0.15 -> bin 0)."""
    raw = np.array([[10.05, 0.01, 0.05, 100.0], [10.15, 0.02, 0.15, 200.0],
                    [-10.1, -0.05, 0.1, 51.0]])
    mean = preprocess_scan(raw, PreprocessConfig(rectifier="none", phase_align=False,
                                                 reduce="mean"))
    np.testing.assert_array_equal(mean.coords_m3, [[0, 50, 0], [512, 50, 0]])
    r_mean = (math.hypot(10.05, 0.01) + math.hypot(10.15, 0.02)) / 2
    expected = [[r_mean, 0.1, 150 / 255], [math.hypot(10.1, 0.05), 0.1, 51 / 255]]
    np.testing.assert_allclose(mean.features_m3, expected, rtol=1e-6)  # float32 features
    np.testing.assert_allclose(mean.points_m3, [[10.1, 0.015, 0.1], [-10.1, -0.05, 0.1]],
                               rtol=0, atol=1e-12)
    # "nearest" keeps one of the two points, not their mean
    near = preprocess_scan(raw, PreprocessConfig(rectifier="none", phase_align=False))
    assert any(np.allclose(near.points_m3[0], p) for p in raw[:2, :3])


def test_input_validation_names_the_field() -> None:
    with pytest.raises(GeometryError, match="points_xyzi_n4"):
        preprocess_scan(np.zeros((10, 3)), PreprocessConfig())
    raw = _raw_scan(7)
    raw[5, 3] = math.nan
    with pytest.raises(GeometryError, match=r"points_xyzi_n4.*\['i'\]"):
        preprocess_scan(raw, PreprocessConfig())
    with pytest.raises(ConfigError, match="rectifier"):
        PreprocessConfig(rectifier="ransac")
    with pytest.raises(ConfigError, match="reduce"):
        PreprocessConfig(reduce="max")


def test_config_round_trip() -> None:
    config = PreprocessConfig(rectifier="none", reduce="mean", intensity_scale=0.5)
    assert from_dict(PreprocessConfig, to_dict(config)) == config


def test_scene_coordinate_targets_at_utm_scale() -> None:
    raw = _raw_scan(8)
    out = preprocess_scan(raw, PreprocessConfig())
    T_gt = pose_from_xyzrpy(620_000.25, 5_735_700.5, -110.0, 0.01, -0.02, 2.5)  # Oxford-like
    center = np.array([620_000.0, 5_735_000.0, -300.0])
    c_w = scene_coordinate_targets(out.points_m3, T_gt, out.T_plane_44, center)
    assert c_w.dtype == np.float64 and c_w.shape == out.points_m3.shape
    sensor = transform(invert(out.T_plane_44), out.points_m3)
    R, t = T_gt[:3, :3], T_gt[:3, 3]
    expected = sensor @ R.T + (t - center)  # t - center is exact in float64 here
    assert np.abs(c_w - expected).max() < 1e-9
    world = transform(T_gt, sensor)
    assert np.abs((world - center) - c_w).max() < 1e-6  # same points, micrometre agreement
    with pytest.raises(GeometryError, match="T_gt_44"):
        scene_coordinate_targets(out.points_m3, np.eye(3), out.T_plane_44, center)
    with pytest.raises(GeometryError, match="center_3"):
        scene_coordinate_targets(out.points_m3, T_gt, out.T_plane_44, [0.0, 1.0])
    with pytest.raises(GeometryError, match="local_points_m3"):
        scene_coordinate_targets(np.zeros((3, 2)), T_gt, out.T_plane_44, center)


# ----------------------------------------------------------------------------- round five
def test_turned_passes_keep_real_points_and_fold_the_turn_into_the_plane() -> None:
    raw = _raw_scan(9)
    config = PreprocessConfig()
    turns = (0.0, 0.7, -2.1)
    outs = preprocess_turns(raw, config, turns)
    base = preprocess_scan(raw, config)
    for name in ("coords_m3", "features_m3", "points_m3", "T_plane_44"):
        np.testing.assert_array_equal(getattr(outs[0], name), getattr(base, name))
    tree = cKDTree(raw[:, :3])
    for angle, out in zip(turns, outs, strict=True):
        R_44 = make_pose(rot_z(angle), np.zeros(3))
        np.testing.assert_allclose(out.T_plane_44, R_44 @ base.T_plane_44, atol=1e-12)
        # every kept point, taken back to the sensor frame, is a point of the raw scan
        sensor_m3 = transform(invert(out.T_plane_44), out.points_m3)
        dist, _ = tree.query(sensor_m3)
        assert dist.max() < 1e-9
        assert len(out.coords_m3) > 1000


def test_a_scan_with_no_point_in_range_gives_no_voxels() -> None:
    far = np.array([[200.0, 0.0, 0.0, 5.0], [0.2, 0.1, 0.0, 5.0], [0.0, -300.0, 1.0, 9.0]])
    out = preprocess_scan(far, PreprocessConfig())
    assert out.coords_m3.shape == (0, 3) and out.features_m3.shape == (0, 3)
    assert out.n_input == 3 and out.n_in_range == 0 and not out.rectified


def test_scan_features_default_to_the_cylindrical_grid() -> None:
    raw = _raw_scan(10)
    out = preprocess_scan(raw, PreprocessConfig(rectifier="none", phase_align=False))
    p = ProjectionConfig()
    keep = filter_range(raw[:, :3], p)
    pts_n3, intensity_n = raw[keep, :3], raw[keep, 3] / 255.0
    grid = voxelize(project(pts_n3, p.scale), p.voxel_size, p.azimuth_bins, "nearest",
                    np.column_stack([intensity_n, pts_n3]))
    np.testing.assert_array_equal(scan_features(grid, intensity_n), out.features_m3)


@pytest.mark.parametrize("scale", [0.0, 1.0 / 255.0, 3.0])
def test_intensity_scale_may_be_zero_or_any_finite_positive(scale: float) -> None:
    assert PreprocessConfig(intensity_scale=scale).intensity_scale == scale


@pytest.mark.parametrize("scale", [-1e-3, math.inf, math.nan])
def test_intensity_scale_must_be_finite_and_not_negative(scale: float) -> None:
    with pytest.raises(ConfigError, match="intensity_scale: expected >= 0"):
        PreprocessConfig(intensity_scale=scale)


def test_phase_bins_divide_the_azimuth_bins() -> None:
    assert PreprocessConfig(phase_bins=1).phase_bins == 1
    cfg = PreprocessConfig(projection=ProjectionConfig(voxel_size=0.3, azimuth_bins=672))
    assert math.degrees(cfg.phase_step_rad) == pytest.approx(16 * 360 / 672, abs=1e-12)
    assert math.degrees(PreprocessConfig().phase_step_rad) == pytest.approx(5.625, abs=1e-12)
    for bins in (0, -16, 24):  # 24 does not divide 1,024
        with pytest.raises(ConfigError, match="phase_bins"):
            PreprocessConfig(phase_bins=bins)


def test_preprocessing_records_are_frozen() -> None:
    out = preprocess_scan(_raw_scan(11), PreprocessConfig())
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.rectified = False  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        PreprocessConfig().reduce = "mean"  # type: ignore[misc]


def test_a_one_point_scan_is_phase_aligned_too() -> None:
    config = PreprocessConfig(rectifier="none")
    out = preprocess_scan(np.array([[10.0, 3.0, 0.5, 7.0]]), config)
    azimuth = math.atan2(out.points_m3[0, 1], out.points_m3[0, 0]) % config.phase_step_rad
    assert min(azimuth, config.phase_step_rad - azimuth) < 1e-12
    assert not np.allclose(out.T_plane_44, np.eye(4))


# --- the ground cut (PreprocessConfig.ground_clearance) ---

def test_a_cut_below_every_point_changes_nothing() -> None:
    """The cut path itself keeps what lies above it: a clearance of -100 m keeps every point."""
    raw = _raw_scan(6)
    a = preprocess_scan(raw, PreprocessConfig())
    b = preprocess_scan(raw, PreprocessConfig(ground_clearance=-100.0))
    for name in ("coords_m3", "features_m3", "points_m3", "T_plane_44"):
        assert np.array_equal(getattr(a, name), getattr(b, name))


def test_the_cut_drops_the_rectified_ground_of_a_tilted_scan() -> None:
    config = PreprocessConfig()
    raw = _raw_scan(8)
    full = preprocess_scan(raw, config)
    cut = preprocess_scan(raw, dataclasses.replace(config, ground_clearance=0.25))
    assert cut.rectified and np.array_equal(cut.T_plane_44, full.T_plane_44)
    level = config.rectify.ground_z + 0.25
    assert cut.points_m3[:, 2].min() > level
    # Every voxel of the cut scan is a voxel of the whole one, and every voxel whose point
    # lies above the level in the whole scan survives the cut.
    key = lambda c: (c[:, 0] * 10_000 + c[:, 1]) * 10_000 + (c[:, 2] + 5_000)  # noqa: E731
    assert np.isin(key(cut.coords_m3), key(full.coords_m3)).all()
    assert np.isin(key(full.coords_m3[full.points_m3[:, 2] > level]), key(cut.coords_m3)).all()
    assert cut.coords_m3.shape[0] < 0.8 * full.coords_m3.shape[0]  # the ground was most


@pytest.mark.parametrize("clearance", [0.05, 0.5])
def test_the_cut_keeps_the_points_above_the_plane_and_a_scan_without_one_whole(clearance):
    from leader.geometry.rectify import Rectification
    from leader.preprocess import drop_ground

    config = PreprocessConfig(ground_clearance=clearance)
    pts = np.array([[5.0, 0.0, 0.1], [5.0, 0.0, 0.14], [5.0, 0.0, 0.2], [5.0, 0.0, 0.7]])
    inten = np.array([1.0, 2.0, 3.0, 4.0])
    level = config.rectify.ground_z + clearance
    kept, kept_inten = drop_ground(Rectification(np.eye(4), pts, True, 10), inten, config)
    np.testing.assert_array_equal(kept.points_rect_n3, pts[pts[:, 2] > level])
    np.testing.assert_array_equal(kept_inten, inten[pts[:, 2] > level])
    assert len(kept_inten) == {0.05: 2, 0.5: 1}[clearance]
    lost = Rectification(np.eye(4), pts, False, 0, "no ground")
    whole, whole_inten = drop_ground(lost, inten, config)
    assert whole is lost and whole_inten is inten
    # No cut configured: nothing changes either.
    same, _ = drop_ground(Rectification(np.eye(4), pts, True, 10), inten, PreprocessConfig())
    np.testing.assert_array_equal(same.points_rect_n3, pts)


def test_a_scan_without_ground_keeps_every_point_under_the_cut() -> None:
    raw = _raw_scan(5, R_tilt=None, ground=False)
    config = PreprocessConfig(ground_clearance=0.25)
    a, b = preprocess_scan(raw, config), preprocess_scan(raw, PreprocessConfig())
    assert not a.rectified
    np.testing.assert_array_equal(a.coords_m3, b.coords_m3)


def test_the_cut_needs_a_rectifier_that_finds_the_ground() -> None:
    with pytest.raises(ConfigError, match=r"ground_clearance.*rectifier='none'"):
        PreprocessConfig(rectifier="none", ground_clearance=0.25)
    assert PreprocessConfig(rectifier="height", ground_clearance=0.25).ground_clearance == 0.25


@settings(max_examples=4)
@given(seed=st.integers(0, 10_000), k=st.integers(-L + 1, L - 1))
def test_the_cut_keeps_the_features_yaw_invariant(seed, k) -> None:
    _check_yaw_invariance(PreprocessConfig(phase_align=False, ground_clearance=0.25),
                          _offset_scan(seed, tilt=TILT), k)


@pytest.mark.parametrize("clearance", [math.inf, -math.inf, math.nan])
def test_ground_clearance_must_be_finite(clearance: float) -> None:
    with pytest.raises(ConfigError, match="ground_clearance"):
        PreprocessConfig(ground_clearance=clearance)


def test_ground_clearance_round_trips() -> None:
    config = PreprocessConfig(ground_clearance=0.25)
    assert from_dict(PreprocessConfig, to_dict(config)) == config


# ----------------------------------------------------------------------------- z-down frames
def test_a_z_down_scan_gives_the_voxels_targets_and_pose_of_its_z_up_twin() -> None:
    """NCLT and Oxford store scans z down: with sensor_up="-z" the network input and the
    targets are those of the same scan stored z up, and T_plane carries the turn, so the
    compensated pose is the z-down frame's."""
    raw = _raw_scan(5)
    flip_44 = np.diag([1.0, -1.0, -1.0, 1.0])
    raw_down = raw * np.array([1.0, -1.0, -1.0, 1.0])
    config = PreprocessConfig(ground_clearance=0.25)
    down_config = dataclasses.replace(
        config, rectify=dataclasses.replace(config.rectify, sensor_up="-z"))
    up, down = preprocess_scan(raw, config), preprocess_scan(raw_down, down_config)
    assert up.rectified and down.rectified
    assert np.array_equal(up.coords_m3, down.coords_m3)
    np.testing.assert_allclose(down.features_m3, up.features_m3, rtol=0, atol=1e-6)
    np.testing.assert_allclose(down.points_m3, up.points_m3, rtol=0, atol=1e-9)
    np.testing.assert_allclose(down.T_plane_44, up.T_plane_44 @ flip_44, rtol=0, atol=1e-12)
    T_up = pose_from_xyzrpy(12.0, -3.0, 1.5, 0.01, -0.02, 2.5)
    T_down = T_up @ flip_44  # the same sensor, its frame stored z down
    center = np.array([10.0, 0.0, -200.0])
    np.testing.assert_allclose(
        scene_coordinate_targets(down.points_m3, T_down, down.T_plane_44, center),
        scene_coordinate_targets(up.points_m3, T_up, up.T_plane_44, center), rtol=0, atol=1e-9)
    # read as z up, the ground lies above the sensor: nothing is rectified and nothing cut
    wrong = preprocess_scan(raw_down, config)
    assert not wrong.rectified and len(wrong.coords_m3) > len(down.coords_m3)
