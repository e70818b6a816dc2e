"""Ground rectification: minimal rotation, T_plane convention, Patchwork++ + RANSAC, fallback."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_geometry_scans import random_tilt, synthetic_scan

from leader.errors import ConfigError, GeometryError
from leader.geometry.rectify import (
    PATCHWORK_FIELDS,
    UP_TURNS,
    PlaneFit,
    Rectification,
    RectifyConfig,
    estimate_ground_plane,
    make_rectifier,
    minimal_rotation,
    orient_upward,
    plane_to_transform,
    ransac_plane,
    rectify,
    refine_plane,
)
from leader.geometry.se3 import axis_angle_to_matrix, is_rotation, rot_z, transform

E_Z = np.array([0.0, 0.0, 1.0])
unit_vectors = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v) > 1e-3)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def test_config_sets_every_patchwork_parameter() -> None:
    import pypatchworkpp

    params = pypatchworkpp.Parameters()
    public = {a for a in dir(params) if not a.startswith("_")}
    assert public == set(PATCHWORK_FIELDS)
    config = RectifyConfig()
    assert all(hasattr(config, name) for name in PATCHWORK_FIELDS)
    assert config.intensity_thr == 0.0  # uninitialised in pypatchworkpp otherwise


def test_config_validation_and_list_coercion() -> None:
    config = RectifyConfig(num_rings_each_zone=[2, 4, 4, 4])  # JSON gives lists
    assert config.num_rings_each_zone == (2, 4, 4, 4)
    with pytest.raises(ConfigError, match="num_sectors_each_zone"):
        RectifyConfig(num_sectors_each_zone=(16, 32))
    with pytest.raises(ConfigError, match="ransac_n"):
        RectifyConfig(ransac_n=2)
    with pytest.raises(ConfigError, match="rectifier"):
        make_rectifier("magic")


@given(n=unit_vectors)
def test_minimal_rotation_takes_n_to_z(n: tuple) -> None:
    n_3 = np.asarray(n)
    R = minimal_rotation(n_3)
    assert is_rotation(R, tol=1e-9)
    np.testing.assert_allclose(R @ (n_3 / np.linalg.norm(n_3)), E_Z, atol=1e-9)
    axis = np.cross(n_3, E_Z)
    if np.linalg.norm(axis) > 1e-6:  # minimal: the rotation axis is n x e_z
        np.testing.assert_allclose(R @ axis, axis, atol=1e-9)


@given(n=unit_vectors.filter(lambda v: v[2] / np.linalg.norm(v) > -0.99), yaw=st.floats(-4, 4))
def test_minimal_rotation_is_yaw_equivariant(n: tuple, yaw: float) -> None:
    """R_plane(Rz n) = Rz R_plane(n) Rz^T."""
    Rz = rot_z(yaw)
    lhs = minimal_rotation(Rz @ np.asarray(n))
    np.testing.assert_allclose(lhs, Rz @ minimal_rotation(np.asarray(n)) @ Rz.T, atol=1e-9)


def test_normal_along_z_gives_identity_without_warnings() -> None:
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        R = minimal_rotation([0.0, 0.0, 2.5])
        T = plane_to_transform([0.0, 0.0, 1.0], 1.8)
    assert np.array_equal(R, np.eye(3))
    np.testing.assert_array_equal(T[:3, :3], np.eye(3))
    np.testing.assert_array_equal(T[:3, 3], [0.0, 0.0, 1.8])
    assert np.all(np.isfinite(T))


def test_antipodal_normal_is_handled() -> None:
    R = minimal_rotation([0.0, 0.0, -1.0])
    assert is_rotation(R)
    np.testing.assert_allclose(R @ [0.0, 0.0, -1.0], E_Z)
    # plane_to_transform orients first: (-n, -d) is the same plane as (n, d)
    np.testing.assert_allclose(plane_to_transform([0, 0, -2.0], -3.6), plane_to_transform(E_Z, 1.8))
    np.testing.assert_allclose(plane_to_transform([0, 0, -1.0], 1.8)[:3, 3], [0, 0, -1.8])


@given(n=unit_vectors.filter(lambda v: abs(v[2]) / np.linalg.norm(v) > 0.5),
       d=st.floats(-5, 5), seed=st.integers(0, 2**32 - 1))  # fmt: skip
def test_transform_makes_the_plane_z0_and_keeps_sensor_on_axis(n: tuple, d: float, seed: int):
    n_3 = np.asarray(n)
    T = plane_to_transform(n_3, d)
    n_up, h = orient_upward(n_3, d)
    assert n_up[2] > 0 and np.isclose(abs(h), abs(d) / np.linalg.norm(n_3))
    # points on the plane n.p + d = 0
    rng = np.random.default_rng(seed)
    u = np.cross(n_up, [1.0, 0.0, 0.0] if abs(n_up[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n_up, u)
    ab = rng.uniform(-50, 50, size=(100, 2))
    on_plane = -h * n_up + ab[:, :1] * u + ab[:, 1:] * v
    assert np.abs(on_plane @ n_3 + d).max() < 1e-9
    assert np.abs(transform(T, on_plane)[:, 2]).max() < 1e-9  # rectified ground: z = 0
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, h], atol=1e-12)  # sensor stays on z axis
    lifted = plane_to_transform(n_3, d, ground_z=0.1)
    assert np.abs(transform(lifted, on_plane)[:, 2] - 0.1).max() < 1e-9


# Each config at a bound of RectifyConfig's validation: (the fields set, accepted).
CONFIG_BOUNDS = [
    ({"min_range": 0.0}, True), ({"min_range": 0.5}, True), ({"min_range": -0.1}, False),
    ({"min_range": 80.0, "max_range": 80.0}, False), ({"ransac_distance": 0.0}, False),
    ({"ransac_n": 3, "ransac_max_points": 3}, True), ({"ransac_max_points": 0}, True),
    ({"ransac_max_points": 2}, False), ({"ransac_iterations": 1}, True),
    ({"ransac_iterations": 0}, False), ({"refine_iterations": 1}, True),
    ({"refine_iterations": 0}, False), ({"min_ground_points": 3}, True),
    ({"min_ground_points": 2}, False), ({"max_tilt_deg": 89.9}, True),
    ({"max_tilt_deg": 90.0}, False), ({"max_tilt_deg": 0.0}, False),
    ({"max_tilt_deg": 0.1}, True), ({"min_sensor_height": 5.0}, False),
    ({"min_sensor_height": 4.9}, True), ({"sensor_height": 0.0}, False),
    ({"sensor_height": 0.01}, True), ({"num_rings_of_interest": 4}, True),
    ({"num_rings_of_interest": 5}, False), ({"ground_z": math.inf}, False),
]


@pytest.mark.parametrize(("fields", "accepted"), CONFIG_BOUNDS)
def test_config_validation_at_its_bounds(fields: dict, accepted: bool) -> None:
    if accepted:
        config = RectifyConfig(**fields)
        assert all(getattr(config, k) == v for k, v in fields.items())
    else:
        with pytest.raises(ConfigError, match="RectifyConfig: invalid"):
            RectifyConfig(**fields)


def test_defaults_are_the_authors_settings_and_the_documented_bounds() -> None:
    """The authors' RANSAC (distance 0.1 m, 3 points, 100 iterations for NCLT), the ground
    half a 0.2 m voxel up, and the plausibility bounds the fallback messages name."""
    c = RectifyConfig()
    assert (c.ransac_distance, c.ransac_n, c.ransac_iterations) == (0.1, 3, 100)
    assert (c.ground_z, c.sensor_up, c.ransac_backend, c.seed) == (0.1, "+z", "numpy", 0)
    assert (c.min_ground_points, c.max_tilt_deg) == (100, 30.0)
    assert (c.min_sensor_height, c.max_sensor_height) == (0.2, 5.0)
    assert (c.refine_least_squares, c.canonical_yaw, c.refine_iterations) == (True, True, 10)


def test_records_are_frozen() -> None:
    import dataclasses

    plane = PlaneFit(E_Z.copy(), 1.8, 200, 150, True)
    rect = Rectification(np.eye(4), np.zeros((0, 3)), True, 0)
    rectifiers = [make_rectifier(name) for name in ("patchwork", "height", "none")]
    for record, name in ((RectifyConfig(), "seed"), (plane, "d"), (rect, "ok"),
                         *((r, "config") for r in rectifiers)):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(record, name, 1)


def test_tilt_of_a_normal_rounded_past_one_is_zero() -> None:
    """|n_z| can round to 1 + 2e-16: the tilt clamps the cosine instead of failing in acos."""
    plane = PlaneFit(np.array([0.0, 0.0, 1.0000000000000002]), 1.8, 200, 150, True)
    assert plane.tilt_deg == 0.0


def test_degenerate_planes_raise() -> None:
    with pytest.raises(GeometryError, match="n_3"):
        minimal_rotation([0.0, 1.0])  # not a 3-vector
    with pytest.raises(GeometryError, match="n_3"):
        minimal_rotation([1e-12, 0.0, 0.0])  # a norm of exactly 1e-12 is too short
    assert is_rotation(minimal_rotation([2e-12, 0.0, 0.0]))
    with pytest.raises(GeometryError, match="n_3"):
        plane_to_transform([0.0, 0.0, 0.0], 1.0)
    with pytest.raises(GeometryError, match="n_3"):
        plane_to_transform([0.0, math.nan, 1.0], 1.0)
    with pytest.raises(GeometryError, match="d"):
        plane_to_transform([0.0, 0.0, 1.0], math.inf)


TILTS = [random_tilt(np.random.default_rng(100 + i), 15.0) for i in range(8)]
TILTS.append(axis_angle_to_matrix([0.6, 0.8, 0.0], math.radians(15.0)) @ rot_z(2.0))
TILTS.append(rot_z(0.7))  # upright, only yawed


@pytest.mark.parametrize("i", range(len(TILTS)))
def test_rectification_recovers_tilt(i: int) -> None:
    R_tilt = TILTS[i]
    scan = synthetic_scan(i, R_tilt_33=R_tilt, sensor_height=1.8)
    config = RectifyConfig()
    rect = rectify(scan.points_n3, config, scan.intensity_n / 255.0)
    assert rect.ok, rect.reason
    ground_normal_sensor = R_tilt.T @ E_Z
    rectified_normal = rect.T_plane_44[:3, :3] @ ground_normal_sensor
    assert _angle_deg(rectified_normal, E_Z) < 0.5
    expected_t = [0.0, 0.0, 1.8 + config.ground_z]  # sensor on the z axis, h above the ground
    np.testing.assert_allclose(rect.T_plane_44[:3, 3], expected_t, atol=0.05)
    z_ground = rect.points_rect_n3[scan.is_ground_n, 2]
    assert abs(np.median(z_ground) - config.ground_z) < 0.03  # ground at the expected height
    np.testing.assert_allclose(rect.points_rect_n3, transform(rect.T_plane_44, scan.points_n3))


def test_rectification_is_yaw_equivariant_and_deterministic() -> None:
    """The refit alone, in the sensor frame, on a flat ground (no canonical frame)."""
    scan = synthetic_scan(3, R_tilt_33=TILTS[3])
    config = RectifyConfig(canonical_yaw=False)
    a = rectify(scan.points_n3, config)
    again = rectify(scan.points_n3, config)
    assert np.array_equal(a.T_plane_44, again.T_plane_44)
    for yaw in (1.1, -2.9):
        Rz = rot_z(yaw)
        b = rectify(scan.points_n3 @ Rz.T, config)
        expected = Rz @ a.T_plane_44[:3, :3] @ Rz.T  # R_plane(Rz n) = Rz R_plane(n) Rz^T
        # Patchwork++ labels other points once the scan turns (its sectors do not); the
        # refit on all points reaches the same plane up to rounding.
        np.testing.assert_allclose(b.T_plane_44[:3, :3], expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.T_plane_44[:3, 3], a.T_plane_44[:3, 3], rtol=0, atol=1e-12)
    unrefined = RectifyConfig(refine_least_squares=False, canonical_yaw=False)
    c, d = rectify(scan.points_n3, unrefined), rectify(scan.points_n3 @ Rz.T, unrefined)
    assert not np.allclose(d.T_plane_44[:3, :3], Rz @ c.T_plane_44[:3, :3] @ Rz.T, atol=1e-9)


def _curbed_scan(seed: int, curb_m: float) -> np.ndarray:
    """A scan whose ground on one side (y > 3 m) is raised by a curb: two near-planes, so the
    refit has more than one fixed point."""
    scan = synthetic_scan(seed)
    points_n3 = scan.points_n3.copy()
    points_n3[scan.is_ground_n & (points_n3[:, 1] > 3.0), 2] += curb_m
    return points_n3


def _yaw_mismatch(config: RectifyConfig, points_n3: np.ndarray, yaw: float) -> float:
    """Largest entry of T_plane(turned scan) - Rz T_plane(scan) Rz^T."""
    Rz = rot_z(yaw)
    a, b = rectify(points_n3, config), rectify(points_n3 @ Rz.T, config)
    assert a.ok and b.ok
    return float(np.abs(b.T_plane_44 - _pose(Rz) @ a.T_plane_44 @ _pose(Rz.T)).max())


def _pose(R_33: np.ndarray) -> np.ndarray:
    T_44 = np.eye(4)
    T_44[:3, :3] = R_33
    return T_44


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 50), curb_m=st.floats(0.05, 0.15), yaw=st.floats(-math.pi, math.pi))
def test_the_fit_in_the_canonical_frame_turns_exactly_with_a_curbed_scan(seed, curb_m, yaw):
    """Patchwork++'s sectors are fixed in the frame it is given, and the refit can settle on
    either side of a curb; fitted in the scan's canonical-azimuth frame, T_plane turns with
    the scan up to rounding."""
    assert _yaw_mismatch(RectifyConfig(), _curbed_scan(seed, curb_m), yaw) < 1e-12


def test_in_the_sensor_frame_a_curb_breaks_the_equivariance() -> None:
    """The control: the same fit in the sensor frame misses by up to 1e-3 (measured)."""
    points_n3 = _curbed_scan(0, 0.08)
    sensor_frame = RectifyConfig(canonical_yaw=False)
    worst = max(_yaw_mismatch(sensor_frame, points_n3, yaw) for yaw in np.linspace(0.1, 6.2, 13))
    assert worst > 1e-5


def test_the_canonical_frame_leaves_a_balanced_scan_in_the_sensor_frame() -> None:
    """A scan whose horizontal centroid is the origin has no canonical azimuth: no turn."""
    from leader.geometry.rectify import canonical_turn

    points_n3 = np.array([[1.0, 0.0, -1.0], [-1.0, 0.0, -1.0], [0.0, 2.0, 0.5], [0.0, -2.0, 0.5]])
    np.testing.assert_array_equal(canonical_turn(points_n3), np.eye(3))
    turn_33 = canonical_turn(points_n3[[0, 2]])
    np.testing.assert_allclose(turn_33 @ np.array([1.0, 2.0, 0.0]), [math.sqrt(5.0), 0.0, 0.0],
                               atol=1e-12)


def test_no_state_carries_over_between_scans_and_no_banner(capfd) -> None:
    config = RectifyConfig()
    scan_a = synthetic_scan(5, R_tilt_33=TILTS[5])
    scan_b = synthetic_scan(6, sensor_height=1.2)
    first = rectify(scan_a.points_n3, config)
    rectify(scan_b.points_n3, config)
    assert np.array_equal(rectify(scan_a.points_n3, config).T_plane_44, first.T_plane_44)
    print("after the fits", flush=True)  # stdout is back where it was, and stderr untouched
    captured = capfd.readouterr()
    assert "INITIALIZATION" not in captured.out and "RNR" not in captured.out
    assert "after the fits" in captured.out and "after the fits" not in captured.err


def test_refit_inliers_are_strictly_within_the_distance_and_three_points_refit() -> None:
    """segment_plane's inlier rule (distance < threshold, a point exactly at it is out), and a
    refit from as few as three inliers (the plane through them exactly)."""
    rng = np.random.default_rng(3)
    flat_n3 = np.column_stack([rng.uniform(-9, 9, (50, 2)), np.zeros(50)])
    points_n3 = np.vstack([flat_n3, [[1.0, 2.0, 0.1]]])  # exactly at the 0.1 m threshold
    n_3, d, inliers_k = refine_plane(points_n3, E_Z, 0.0, 0.1, 10)
    assert np.array_equal(inliers_k, np.arange(50)) and abs(d) < 1e-12
    n_3, d, inliers_k = ransac_plane(points_n3, RectifyConfig(ransac_max_points=0))
    assert np.array_equal(inliers_k, np.arange(50))  # RANSAC's own inlier rule, the same
    three_n3 = np.array([[0.0, 0.0, 0.01], [5.0, 0.0, 0.02], [0.0, 5.0, 0.03]])
    n_3, d, inliers_k = refine_plane(three_n3, E_Z, 0.0, 0.1, 10)
    assert len(inliers_k) == 3 and np.abs(three_n3 @ n_3 + d).max() < 1e-12


@pytest.mark.parametrize(("canonical_yaw", "reason"),
                         [(False, "ground points"), (True, "ground tilt")])
def test_fallback_to_identity_without_ground(canonical_yaw: bool, reason: str) -> None:
    """Walls only: Patchwork++ finds too few ground points in the sensor frame, and in the
    canonical frame a few on the walls, whose plane is vertical: both fall back."""
    scan = synthetic_scan(2, ground=False)
    rect = rectify(scan.points_n3, RectifyConfig(canonical_yaw=canonical_yaw))
    assert not rect.ok and reason in rect.reason
    assert np.array_equal(rect.T_plane_44, np.eye(4))
    assert np.array_equal(rect.points_rect_n3, scan.points_n3)


FLIP_33 = np.diag([1.0, -1.0, -1.0])  # a z-down sensor frame (Oxford, NCLT): pi about x


@pytest.mark.parametrize("i", [0, 3])
def test_a_z_down_scan_rectifies_as_its_z_up_twin(i: int) -> None:
    """The same scan in a z-down frame: with sensor_up="-z" the rectified points are those of
    the z-up scan and T_plane differs by the turn; read as z-up, its ground is above it."""
    scan = synthetic_scan(i, R_tilt_33=TILTS[i])
    up = rectify(scan.points_n3, RectifyConfig(), scan.intensity_n / 255.0)
    down_n3 = scan.points_n3 @ FLIP_33.T
    down = rectify(down_n3, RectifyConfig(sensor_up="-z"), scan.intensity_n / 255.0)
    assert up.ok and down.ok, (up.reason, down.reason)
    np.testing.assert_allclose(down.points_rect_n3, up.points_rect_n3, rtol=0, atol=1e-9)
    np.testing.assert_allclose(down.T_plane_44[:3, :3], up.T_plane_44[:3, :3] @ FLIP_33,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(down.points_rect_n3, transform(down.T_plane_44, down_n3),
                               rtol=0, atol=1e-12)
    wrong = rectify(down_n3, RectifyConfig(), scan.intensity_n / 255.0)
    assert not wrong.ok and "sensor height" in wrong.reason


def test_a_z_down_scan_without_ground_is_still_turned_up() -> None:
    scan = synthetic_scan(2, ground=False)
    rect = rectify(scan.points_n3 @ FLIP_33.T, RectifyConfig(sensor_up="-z"))
    assert not rect.ok
    np.testing.assert_array_equal(rect.T_plane_44[:3, :3], FLIP_33)
    np.testing.assert_array_equal(rect.points_rect_n3, scan.points_n3)


def test_sensor_up_names_a_proper_turn_onto_z() -> None:
    for name, R_33 in UP_TURNS.items():
        assert is_rotation(R_33) and np.allclose(R_33 @ (E_Z if name == "+z" else -E_Z), E_Z)
    with pytest.raises(ConfigError, match="sensor_up"):
        RectifyConfig(sensor_up="z")


def test_fallback_on_implausible_planes() -> None:
    ceiling_only = synthetic_scan(2, ground=False, ceiling=3.0)  # a "ground" above the sensor
    plane = estimate_ground_plane(ceiling_only.points_n3, RectifyConfig())
    assert not plane.ok and "sensor height" in plane.reason
    tilted = synthetic_scan(4, R_tilt_33=axis_angle_to_matrix([1, 0, 0], math.radians(12)))
    rect = rectify(tilted.points_n3, RectifyConfig(max_tilt_deg=5.0))
    assert not rect.ok and "tilt" in rect.reason
    assert np.array_equal(rect.T_plane_44, np.eye(4))
    assert not rectify(tilted.points_n3[:50], RectifyConfig()).ok  # too few points


def test_plane_fit_fields() -> None:
    scan = synthetic_scan(8, R_tilt_33=TILTS[0])
    plane = estimate_ground_plane(scan.points_n3, RectifyConfig())
    assert plane.ok and plane.normal_3[2] > 0
    assert np.isclose(np.linalg.norm(plane.normal_3), 1.0)
    assert plane.n_ground <= len(scan.points_n3) and plane.n_inliers <= len(scan.points_n3)
    assert plane.n_inliers > 0.9 * scan.is_ground_n.sum()  # refined on all points
    assert plane.d == pytest.approx(1.8, abs=0.05)
    assert plane.tilt_deg == pytest.approx(_angle_deg(TILTS[0].T @ E_Z, E_Z), abs=0.5)


def test_height_rectifier_keeps_the_tilt_and_moves_the_ground_height() -> None:
    R_tilt = TILTS[0]
    scan = synthetic_scan(0, R_tilt_33=R_tilt, sensor_height=1.8)
    level = make_rectifier("patchwork")(scan.points_n3)
    lift = make_rectifier("height")(scan.points_n3)
    assert lift.ok and np.array_equal(lift.T_plane_44[:3, :3], np.eye(3))
    assert lift.T_plane_44[2, 3] == level.T_plane_44[2, 3]  # the same plane, its height
    np.testing.assert_array_equal(lift.points_rect_n3[:, :2], scan.points_n3[:, :2])
    # The ground keeps its tilt: its fitted normal is still R_tilt^T e_z, not e_z.
    ground = lift.points_rect_n3[scan.is_ground_n]
    normal = np.linalg.svd(ground - ground.mean(0))[2][-1]
    tilt = _angle_deg(R_tilt.T @ E_Z, E_Z)
    assert tilt > 5 and _angle_deg(np.sign(normal[2]) * normal, R_tilt.T @ E_Z) < 0.5
    # The lifted sensor is still its 1.8 m height from the tilted ground plane.
    sensor_3 = lift.T_plane_44[:3, 3]
    assert abs(normal @ (sensor_3 - ground.mean(0))) == pytest.approx(1.8, abs=0.05)


def test_identity_rectifier() -> None:
    scan = synthetic_scan(1)
    rect = make_rectifier("none")(scan.points_n3)
    assert rect.ok and np.array_equal(rect.T_plane_44, np.eye(4))
    assert np.array_equal(rect.points_rect_n3, scan.points_n3)
    assert make_rectifier("patchwork")(scan.points_n3).ok


@pytest.mark.parametrize(("backend", "max_points"), [("numpy", 0), ("numpy", 1000), ("open3d", 0)])
def test_ransac_backends_find_the_plane_among_outliers(backend: str, max_points: int) -> None:
    rng = np.random.default_rng(11)
    n_true = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    u = np.cross(n_true, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n_true, u)
    ab = rng.uniform(-20, 20, size=(3000, 2))
    plane_pts = -1.5 * n_true + ab[:, :1] * u + ab[:, 1:] * v + rng.normal(0, 0.02, (3000, 1))
    outliers = rng.uniform([-20, -20, -5], [20, 20, 5], size=(2000, 3))
    pts = np.vstack([plane_pts, outliers])
    config = RectifyConfig(
        ransac_backend=backend, ransac_iterations=200, ransac_max_points=max_points
    )
    n_3, d, inliers = ransac_plane(pts, config)
    n_up, d_up = orient_upward(n_3, d)
    assert _angle_deg(n_up, n_true) < 2.0 and d_up == pytest.approx(1.5, abs=0.1)  # 3-point fit
    assert np.count_nonzero(inliers < 3000) > 0.95 * 3000  # ~all plane points, few outliers
    assert np.count_nonzero(inliers >= 3000) < 0.05 * 2000
    n_3, d, refined = refine_plane(pts, n_3, d, config.ransac_distance, 10)
    n_3, d = orient_upward(n_3, d)
    assert _angle_deg(n_3, n_true) < 0.1 and d == pytest.approx(1.5, abs=0.01)
    assert np.count_nonzero(refined < 3000) > 0.999 * 3000  # 0.1 m is 5 sigma of the noise
    if backend == "numpy":  # bit-reproducible
        again = ransac_plane(pts, config)
        assert np.array_equal(again[0], ransac_plane(pts, config)[0])
        assert np.array_equal(again[2], inliers)


def test_plausibility_bounds_are_inclusive_and_the_cosine_is_clamped() -> None:
    from leader.geometry.rectify import _implausible

    config = RectifyConfig()
    assert _implausible(E_Z, 0.2, config) == "" and _implausible(E_Z, 5.0, config) == ""
    assert "sensor height" in _implausible(E_Z, 5.01, config)
    assert "sensor height" in _implausible(E_Z, 0.19, config)
    assert _implausible(np.array([0.0, 0.0, 1.0000000000000002]), 1.8, config) == ""


def test_intensities_must_match_the_points_and_fallbacks_carry_no_plane() -> None:
    scan = synthetic_scan(1)
    with pytest.raises(GeometryError, match="intensity_n"):
        rectify(scan.points_n3, RectifyConfig(), np.zeros(len(scan.points_n3) - 1))
    plane = estimate_ground_plane(scan.points_n3[:50], RectifyConfig())  # too few points
    assert not plane.ok and (plane.d, plane.n_ground, plane.n_inliers) == (0.0, 0, 0)
    assert make_rectifier("none")(scan.points_n3).n_ground == 0
