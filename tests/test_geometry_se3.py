"""SO(3) exp/log, pose interpolation and rotation angles in float64."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from leader.errors import GeometryError
from leader.geometry import se3

angles = st.one_of(st.floats(0.0, 1e-6), st.floats(1e-6, 3.0), st.floats(np.pi - 1e-4, np.pi))


def _rotvec(seed: int, angle: float) -> np.ndarray:
    axis = np.random.default_rng(seed).normal(size=3)
    return axis / np.linalg.norm(axis) * angle


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), angles)
def test_exp_matches_scipy_and_log_inverts_it(seed: int, angle: float) -> None:
    w = _rotvec(seed, angle)[None]
    R = se3.so3_exp(w)
    assert np.abs(R - Rotation.from_rotvec(w).as_matrix()).max() < 1e-14
    assert se3.is_rotation(R[0], tol=1e-13)
    back = se3.so3_log(R)
    if angle < np.pi - 1e-7:
        assert np.abs(back - w).max() < 1e-12
    else:  # at pi, w and -w are the same rotation
        assert min(np.abs(back - w).max(), np.abs(back + w).max()) < 1e-7
    assert np.abs(se3.so3_exp(back) - R).max() < 1e-13


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), angles)
def test_rotation_angle_resolves_tiny_and_large_angles(seed: int, angle: float) -> None:
    R = Rotation.from_rotvec(_rotvec(seed, angle)).as_matrix()
    got = np.radians(se3.rotation_angle_deg(np.eye(3), R))
    assert abs(got - angle) <= 1e-14 + 1e-12 * angle  # arccos alone: ~1e-8 rad near 0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_vectorised_interpolation_matches_the_scalar_slerp(seed: int, alpha: float) -> None:
    rng = np.random.default_rng(seed)
    A, B = se3.random_pose(rng), se3.random_pose(rng)
    got = se3.interpolate_poses_between(A[None], B[None], np.array([alpha]))[0]
    assert np.abs(got - se3.interpolate_pose(A, B, alpha)).max() < 1e-9
    start = se3.interpolate_poses_between(A[None], B[None], np.array([0.0]))[0]
    assert np.array_equal(start, A)  # exactly the first pose at alpha = 0


# --- the basic operations against SciPy and by hand (found by tools/mutation.py) ---

ANGLE = st.floats(-np.pi, np.pi)


def _rotation(seed: int) -> np.ndarray:
    return Rotation.random(random_state=seed).as_matrix()


@given(ANGLE)
def test_axis_rotations_match_scipy(angle: float) -> None:
    for axis, fn in (("x", se3.rot_x), ("y", se3.rot_y), ("z", se3.rot_z)):
        np.testing.assert_allclose(fn(angle), Rotation.from_euler(axis, angle).as_matrix(),
                                   atol=1e-15)


@given(ANGLE, st.floats(-np.pi / 2, np.pi / 2), ANGLE)
def test_euler_angles_match_scipy_and_round_trip(roll: float, pitch: float, yaw: float) -> None:
    R = se3.euler_to_matrix(roll, pitch, yaw)  # Rz(yaw) Ry(pitch) Rx(roll): extrinsic xyz
    np.testing.assert_allclose(R, Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix(),
                               atol=1e-15)
    T = se3.pose_from_xyzrpy(1.0, -2.0, 3.0, roll, pitch, yaw)
    x, y, z, *rpy = se3.xyzrpy_from_pose(T)
    assert (x, y, z) == (1.0, -2.0, 3.0)
    np.testing.assert_allclose(se3.euler_to_matrix(*rpy), R, atol=1e-13)  # gimbal lock too


def test_euler_angles_by_hand_and_at_gimbal_lock() -> None:
    assert se3.matrix_to_euler(se3.rot_z(0.3)) == (0.0, 0.0, 0.3)
    roll, pitch, yaw = se3.matrix_to_euler(se3.rot_x(-0.4) @ np.eye(3))
    assert (roll, pitch, yaw) == (-0.4, 0.0, 0.0)
    locked = se3.euler_to_matrix(0.2, np.pi / 2, 0.5)  # only yaw - roll is observable
    roll, pitch, yaw = se3.matrix_to_euler(locked)
    assert roll == 0.0 and pitch == np.pi / 2
    np.testing.assert_allclose(se3.euler_to_matrix(roll, pitch, yaw), locked, atol=1e-15)


@given(st.integers(0, 10_000))
def test_pose_assembly_inverse_and_transform_by_hand(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R, t = _rotation(seed), rng.normal(0, 100, 3)
    T = se3.make_pose(R, t.reshape(3, 1))
    assert T.dtype == np.float64 and np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0])
    assert np.array_equal(T[:3, :3], R) and np.array_equal(T[:3, 3], t)
    np.testing.assert_allclose(se3.invert(T) @ T, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(T @ se3.invert(T), np.eye(4), atol=1e-12)
    pts = rng.normal(0, 10, (5, 3))
    by_hand = (T @ np.column_stack([pts, np.ones(5)]).T).T[:, :3]
    np.testing.assert_allclose(se3.transform(T, pts), by_hand, atol=1e-12)


def test_points_are_checked() -> None:
    np.testing.assert_array_equal(se3.as_points([[1, 2, 3]]), [[1.0, 2.0, 3.0]])
    for bad in (np.zeros((4, 2)), np.zeros(3), np.zeros((2, 3, 1))):
        with pytest.raises(GeometryError, match=r"scan_n3: expected shape \(N, 3\)"):
            se3.as_points(bad, "scan_n3")
    for value in (np.nan, np.inf):
        with pytest.raises(GeometryError, match="NaN or infinite"):
            se3.as_points([[0.0, value, 0.0]])


def test_skew_pose_error_and_projection_by_hand() -> None:
    v, w = np.array([1.0, -2.0, 0.5]), np.array([0.3, 4.0, -1.0])
    np.testing.assert_allclose(se3.skew(v) @ w, np.cross(v, w), atol=1e-15)
    np.testing.assert_allclose(se3.axis_angle_to_matrix([0.0, 0.0, 1.0], 0.3), se3.rot_z(0.3),
                               atol=1e-15)
    np.testing.assert_allclose(se3.axis_angle_to_matrix([0.0, 1.0, 0.0], -2.0), se3.rot_y(-2.0),
                               atol=1e-15)
    T_a = se3.make_pose(se3.rot_z(0.1), [1.0, 2.0, 3.0])
    T_b = se3.make_pose(se3.rot_z(0.1) @ se3.rot_x(np.deg2rad(2.0)), [4.0, 6.0, 3.0])
    t_err, r_err = se3.pose_error(T_a, T_b)
    assert t_err == 5.0 and r_err == pytest.approx(2.0, abs=1e-12)
    R = _rotation(4)
    noisy = R + np.random.default_rng(0).normal(0, 1e-3, (3, 3))
    np.testing.assert_allclose(se3.project_to_so3(noisy), R, atol=5e-3)
    assert se3.is_rotation(se3.project_to_so3(noisy))
    assert se3.is_rotation(se3.project_to_so3(-R))  # det -1 in, a rotation out
    assert se3.is_rotation(R) and not se3.is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not se3.is_rotation(1.001 * R) and not se3.is_rotation(np.eye(4))
    assert not se3.is_rotation(np.full((3, 3), np.nan))
    assert se3.is_rotation(1.0005 * R, tol=2e-3) and not se3.is_rotation(1.0005 * R)


@given(st.integers(0, 10_000))
def test_quaternions_match_scipy(seed: int) -> None:
    R = _rotation(seed)
    q = se3.matrix_to_quaternion(R)  # (w, x, y, z), w >= 0
    xyzw = Rotation.from_matrix(R).as_quat(canonical=True)
    np.testing.assert_allclose(q, np.roll(xyzw, 1), atol=1e-12)
    np.testing.assert_allclose(se3.quaternion_to_matrix(3.0 * q), R, atol=1e-12)


def test_quaternions_of_half_turns_take_every_branch() -> None:
    for i, axis in enumerate(np.eye(3)):  # trace -1: each argmax of the diagonal
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        q = se3.matrix_to_quaternion(R)
        np.testing.assert_allclose(np.abs(q), np.r_[0.0, axis], atol=1e-12)
        np.testing.assert_allclose(se3.quaternion_to_matrix(q), R, atol=1e-12)
        tilted = R @ se3.rot_x(0.3) if i else R @ se3.rot_y(0.3)
        np.testing.assert_allclose(se3.quaternion_to_matrix(se3.matrix_to_quaternion(tilted)),
                                   tilted, atol=1e-12)


def test_random_rotations_and_poses() -> None:
    rng = np.random.default_rng(0)
    poses = [se3.random_pose(rng, translation_scale=3.0) for _ in range(400)]
    assert all(se3.is_rotation(T[:3, :3]) for T in poses)
    t = np.array([T[:3, 3] for T in poses])
    assert np.std(t) == pytest.approx(3.0, rel=0.08)  # 4x the 2 % spread of a std of 1,200
    default = np.array([se3.random_pose(rng)[:3, 3] for _ in range(400)])
    assert np.std(default) == pytest.approx(10.0, rel=0.08)  # the default scale


def test_interpolation_by_hand() -> None:
    T_a = se3.make_pose(se3.rot_z(np.deg2rad(170.0)), [0.0, 0.0, 0.0])
    T_b = se3.make_pose(se3.rot_z(np.deg2rad(-170.0)), [2.0, 4.0, -6.0])
    np.testing.assert_allclose(se3.interpolate_pose(T_a, T_b, 0.0), T_a, atol=1e-12)
    np.testing.assert_allclose(se3.interpolate_pose(T_a, T_b, 1.0), T_b, atol=1e-12)
    mid = se3.interpolate_pose(T_a, T_b, 0.5)  # the short way round: through 180 deg
    np.testing.assert_allclose(mid[:3, :3], se3.rot_z(np.pi), atol=1e-12)
    np.testing.assert_allclose(mid[:3, 3], [1.0, 2.0, -3.0], atol=1e-15)
    quarter = se3.interpolate_pose(np.eye(4), se3.make_pose(se3.rot_x(1.0), np.zeros(3)), 0.25)
    np.testing.assert_allclose(quarter[:3, :3], se3.rot_x(0.25), atol=1e-12)


def test_interpolation_between_equal_rotations_moves_only_the_translation() -> None:
    R = _rotation(2)  # its quaternion's dot with itself rounds to 1 + 2e-16 (arccos needs a clip)
    T_a, T_b = se3.make_pose(R, [0.0, 0.0, 0.0]), se3.make_pose(R, [10.0, 0.0, -5.0])
    got = se3.interpolate_pose(T_a, T_b, 0.3)
    np.testing.assert_allclose(got[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(got[:3, 3], [3.0, 0.0, -1.5], atol=1e-15)


def test_exp_of_tiny_angles_keeps_its_relative_accuracy() -> None:
    """Below 1e-4 rad the series replaces sin(t) / t: the antisymmetric part a [w]x keeps a
    relative error of 1e-12 (the next series term is t^4 / 120, 1e-18 here)."""
    w = np.array([3e-5, -6e-5, 6e-5])  # 9e-5 rad
    R, want = se3.so3_exp(w[None])[0], Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose((R - R.T) / 2, (want - want.T) / 2, rtol=1e-12, atol=0)
