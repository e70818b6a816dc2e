"""SO(3) exp/log, pose interpolation and rotation angles in float64."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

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
