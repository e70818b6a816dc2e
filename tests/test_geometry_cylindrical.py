"""Cylindrical projection (eq. geo_proj), its inverse (eq. inv_proj) and the range filter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.config import ProjectionConfig
from leader.errors import GeometryError
from leader.geometry.cylindrical import project, range_filter, unproject
from leader.geometry.se3 import rot_z

SCALE = ProjectionConfig().scale  # 1024 * 0.2 / (2 pi)


def _points(seed: int, n: int, r_min: float = 1.0, r_max: float = 100.0) -> np.ndarray:
    """Points with r_min < |p| < r_max, azimuth everywhere including the +-pi seam."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(r_min, r_max, n)
    az = rng.uniform(-np.pi, np.pi, n)
    elev = rng.uniform(-0.6, 0.6, n)
    pts = np.stack([r * np.cos(elev) * np.cos(az), r * np.cos(elev) * np.sin(az),
                    r * np.sin(elev)], axis=1)  # fmt: skip
    return np.vstack([pts, [[-5.0, 0.0, 1.0], [-5.0, -0.0, 1.0], [0.0, 7.0, -2.0]]])


@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(0.5, 200.0))
def test_round_trip_error_below_1e9(seed: int, scale: float) -> None:
    pts = _points(seed, 500)
    back = unproject(project(pts, scale), scale)
    assert np.abs(back - pts).max() < 1e-9


def test_projection_values_and_dtype() -> None:
    pts = np.array([[1.0, 0.0, 0.5], [0.0, 2.0, -1.0], [-3.0, 0.0, 0.0], [0.0, -4.0, 2.0]])
    proj = project(pts, SCALE)
    assert proj.dtype == np.float64
    expected_az = SCALE * np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    np.testing.assert_allclose(proj[:, 0], expected_az, atol=1e-12)
    np.testing.assert_allclose(proj[:, 1], [1.0, 2.0, 3.0, 4.0], atol=1e-12)
    np.testing.assert_array_equal(proj[:, 2], pts[:, 2])
    assert np.all(proj[:, 0] > -np.pi * SCALE) and np.all(proj[:, 0] <= np.pi * SCALE)


@given(seed=st.integers(0, 2**32 - 1), yaw=st.floats(-3.0, 3.0))
def test_yaw_becomes_an_azimuth_shift(seed: int, yaw: float) -> None:
    pts = _points(seed, 200)
    a, b = project(pts, SCALE), project(pts @ rot_z(yaw).T, SCALE)
    period = 2 * np.pi * SCALE
    shift = np.mod(b[:, 0] - a[:, 0] - SCALE * yaw + period / 2, period) - period / 2
    assert np.abs(shift).max() < 1e-9
    np.testing.assert_allclose(b[:, 1:], a[:, 1:], atol=1e-9)


def test_unproject_accepts_wrapped_azimuth() -> None:
    pts = _points(3, 100)
    proj = project(pts, SCALE)
    proj[:, 0] = np.mod(proj[:, 0], 2 * np.pi * SCALE)  # [0, L_x * delta) as after voxelizing
    assert np.abs(unproject(proj, SCALE) - pts).max() < 1e-9


def test_range_filter_is_strict_and_uses_the_3d_norm() -> None:
    pts = np.array([
        [1.0, 0.0, 0.0],      # |p| = 1 exactly: dropped (strict)
        [100.0, 0.0, 0.0],    # |p| = 100 exactly: dropped
        [0.8, 0.0, 0.8],      # r_xy 0.8 < 1 but |p| 1.13 > 1: kept (3D norm)
        [99.0, 0.0, 20.0],    # r_xy 99 < 100 but |p| 101 > 100: dropped
        [0.5, 0.5, 0.5],      # |p| 0.87: dropped
        [50.0, -20.0, 3.0],   # kept
    ])  # fmt: skip
    mask = range_filter(pts, 1.0, 100.0)
    assert mask.dtype == np.bool_
    np.testing.assert_array_equal(mask, [False, False, True, False, False, True])


def test_errors_name_the_field() -> None:
    with pytest.raises(GeometryError, match="points_n3"):
        project(np.zeros((4, 2)), SCALE)
    with pytest.raises(GeometryError, match="NaN"):
        project(np.array([[1.0, math.nan, 0.0]]), SCALE)
    with pytest.raises(GeometryError, match="scale"):
        unproject(np.zeros((1, 3)), 0.0)
    with pytest.raises(GeometryError, match="min_range"):
        range_filter(np.zeros((1, 3)), 5.0, 1.0)
    # the bounds of 0 <= min < max: min 0 and a small max are fine; min == max and min < 0 not
    np.testing.assert_array_equal(range_filter(np.array([[0.5, 0.0, 0.0]]), 0.0, 0.6), [True])
    for low, high in ((2.0, 2.0), (-0.5, 3.0)):
        with pytest.raises(GeometryError, match="min_range"):
            range_filter(np.zeros((1, 3)), low, high)
