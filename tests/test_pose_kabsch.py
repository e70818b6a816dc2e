"""Weighted Kabsch fit and the pose compensation (eq. pose_comp)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import PoseError
from leader.geometry.se3 import (
    invert,
    is_rotation,
    make_pose,
    pose_from_xyzrpy,
    random_pose,
    transform,
)
from leader.pose import compensate_pose, kabsch, kabsch_batch

seeds = st.integers(0, 2**32 - 1)


@given(seed=seeds, n=st.integers(3, 300))
def test_exact_on_noise_free_data(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    T_44 = random_pose(rng, 100.0)
    src = rng.uniform(-30, 30, (n, 3))
    np.testing.assert_allclose(kabsch(src, transform(T_44, src)), T_44, atol=1e-9)


def test_planar_points_give_a_rotation_not_a_reflection() -> None:
    rng = np.random.default_rng(1)
    src = np.c_[rng.uniform(-10, 10, (30, 2)), np.zeros(30)]
    T_44 = random_pose(rng)
    T_fit = kabsch(src, transform(T_44, src))
    assert is_rotation(T_fit[:3, :3])
    np.testing.assert_allclose(T_fit, T_44, atol=1e-9)


def test_reflected_target_still_yields_a_rotation() -> None:
    rng = np.random.default_rng(2)
    src = rng.normal(size=(20, 3))
    assert is_rotation(kabsch(src, src * [1.0, 1.0, -1.0])[:3, :3])


def test_weights_are_honoured() -> None:
    rng = np.random.default_rng(3)
    src = rng.uniform(-20, 20, (60, 3))
    T_44 = random_pose(rng, 50.0)
    dst = transform(T_44, src)
    dst[40:] = rng.uniform(-50, 50, (20, 3))  # outliers
    w = np.r_[np.ones(40), np.zeros(20)]
    np.testing.assert_allclose(kabsch(src, dst, w), T_44, atol=1e-9)
    assert np.abs(kabsch(src, dst) - T_44).max() > 1e-2  # unweighted: pulled by outliers
    # Integer weights act like repeated rows.
    dst_noisy = transform(T_44, src) + rng.normal(0, 0.1, src.shape)
    reps = rng.integers(1, 4, 60)
    np.testing.assert_allclose(
        kabsch(src, dst_noisy, reps.astype(float)),
        kabsch(np.repeat(src, reps, 0), np.repeat(dst_noisy, reps, 0)),
        atol=1e-10,
    )


def test_batch_matches_single() -> None:
    """Also for weights that sum to less than one (entries 3 and 4): only their ratios count."""
    rng = np.random.default_rng(4)
    src, dst = rng.normal(size=(5, 10, 3)), rng.normal(size=(5, 10, 3))
    w = rng.random((5, 10))
    w[3:] *= 1e-3
    T_b = kabsch_batch(src, dst, w)
    for b in range(5):
        np.testing.assert_allclose(T_b[b], kabsch(src[b], dst[b], w[b]), atol=1e-12)
        np.testing.assert_allclose(kabsch(src[b], dst[b], w[b] * 1e3), T_b[b], atol=1e-12)
    assert not np.allclose(T_b[3], kabsch_batch(src[3:4], dst[3:4])[0], atol=1e-3)


def test_kabsch_errors() -> None:
    pts = np.ones((4, 3))
    with pytest.raises(PoseError, match="sum to zero"):
        kabsch(pts, pts, np.zeros(4))
    with pytest.raises(PoseError, match="non-negative"):
        kabsch(pts, pts, -np.ones(4))
    with pytest.raises(PoseError, match="must be equal"):
        kabsch(pts, np.ones((3, 3)))


def test_compensate_pose_hand_computation() -> None:
    """T_final = T* . T_plane with T_plane of eq. rectify; see compensate_pose's docstring."""
    c, s = np.cos(0.1), np.sin(0.1)
    T_plane = np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 1.5], [0, 0, 0, 1.0]])  # Rx(0.1)
    T_star = np.array([[0, -1, 0, 10], [1, 0, 0, 20], [0, 0, 1, 3], [0, 0, 0, 1.0]])  # Rz(90)
    expected = np.array(
        [[0, -c, s, 10.0], [1, 0, 0, 20.0], [0, s, c, 4.5], [0, 0, 0, 1.0]]
    )
    np.testing.assert_allclose(compensate_pose(T_star, T_plane), expected, atol=1e-15)


@given(seed=seeds)
def test_compensation_round_trip(seed: int) -> None:
    """Rectify raw points, solve T* on rectified -> world, compensate: the raw sensor pose."""
    rng = np.random.default_rng(seed)
    T_gt = random_pose(rng, 100.0)  # raw sensor -> world
    T_plane = pose_from_xyzrpy(0, 0, rng.uniform(-2, 2), *rng.uniform(-0.1, 0.1, 2), 0.0)
    raw = rng.uniform(-30, 30, (50, 3))
    T_star = kabsch(transform(T_plane, raw), transform(T_gt, raw))
    np.testing.assert_allclose(compensate_pose(T_star, T_plane), T_gt, atol=1e-9)


def test_compensate_rejects_non_rigid() -> None:
    with pytest.raises(PoseError, match="T_plane_44: not a rigid"):
        compensate_pose(np.eye(4), make_pose(2 * np.eye(3), np.zeros(3)))
    # A rotation block off by 0.1 % is not a rotation (R^T R - I = 2e-3 >> the 1e-6 tolerance).
    with pytest.raises(PoseError, match="T_star_44: not a rigid"):
        compensate_pose(make_pose(1.001 * np.eye(3), np.zeros(3)), np.eye(4))
    with pytest.raises(PoseError, match=r"T_star_44: expected a \(4, 4\)"):
        compensate_pose(np.eye(3), np.eye(4))
    assert np.allclose(compensate_pose(np.eye(4), invert(np.eye(4))), np.eye(4))


def test_batch_weights_are_normalised_and_zero_rows_fall_back_to_uniform():
    """Entry 0: all-zero weights = the uniform fit; entry 1: weights scaled by 7 = the same
    fit; entry 2: one zero weight drops that (corrupted) correspondence exactly."""
    rng = np.random.default_rng(12)
    src = rng.uniform(-10, 10, (3, 6, 3))
    T_true = random_pose(rng, 20.0)
    dst = src @ T_true[:3, :3].T + T_true[:3, 3] + rng.normal(0, 0.01, (3, 6, 3))
    dst[2, 0] += 50.0
    w = np.stack([np.zeros(6), np.full(6, 7.0), np.r_[0.0, np.ones(5)]])
    got = kabsch_batch(src, dst, w)
    uniform = kabsch_batch(src, dst)
    np.testing.assert_allclose(got[:2], uniform[:2], atol=1e-12)
    np.testing.assert_allclose(got[2], kabsch_batch(src[2:, 1:], dst[2:, 1:])[0], atol=1e-12)
    assert np.all(np.isfinite(got))


def test_one_correspondence_gives_the_pure_translation() -> None:
    """A single pair fixes no rotation: the fit is the identity rotation plus dst - src."""
    T = kabsch(np.array([[1.0, 2.0, 3.0]]), np.array([[4.0, 0.0, -1.0]]))
    np.testing.assert_allclose(T, make_pose(np.eye(3), [3.0, -2.0, -4.0]), atol=1e-12)
