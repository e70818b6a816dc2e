"""Phase alignment (``leader.geometry.phase``) and the grid registry (``leader.geometry.grids``).

Both were covered only through the preprocessing, relocalizer and ablation tests. Here each
function is pinned directly: the canonical azimuth by hand and under turns, the sub-grid offset
in [0, step), the aligned scan of any turned copy equal to the aligned scan turned by whole grid
steps; the Cartesian grid's offset, period and features by hand, and both grids' round trips.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.config import GRID_KINDS, ProjectionConfig
from leader.errors import GeometryError
from leader.geometry.cylindrical import project, unproject
from leader.geometry.grids import (
    GRIDS,
    cartesian_offset_m,
    get_grid,
    voxel_points,
)
from leader.geometry.phase import align_phase, canonical_azimuth, phase_offset
from leader.geometry.se3 import rot_z

STEP = 2 * math.pi / 64  # 5.625 deg: the 16-bin stride at 1,024 bins


def _scan(seed: int, n: int = 200) -> np.ndarray:
    """Points spread on every side but with a clear horizontal centroid (a shifted cloud)."""
    rng = np.random.default_rng(seed)
    pts_n3 = rng.normal(size=(n, 3)) * [20.0, 20.0, 2.0]
    pts_n3[:, :2] += rng.normal(size=2) * 10.0 + [8.0, 0.0]
    return pts_n3


def _turned(pts_n3: np.ndarray, theta: float) -> np.ndarray:
    return pts_n3 @ rot_z(theta).T


def _angle_diff(a: float, b: float) -> float:
    """a - b wrapped to (-pi, pi]."""
    return math.remainder(a - b, 2 * math.pi)


# ----------------------------------------------------------------------------- phase
def test_canonical_azimuth_is_the_direction_of_the_horizontal_centroid() -> None:
    # By hand: centroid (1, 1) -> 45 deg; (-2, 0) -> 180 deg; (0, -3) -> -90 deg; z ignored.
    assert canonical_azimuth([[1.0, 0.0, 5.0], [0.0, 1.0, -7.0]]) == pytest.approx(math.pi / 4)
    assert canonical_azimuth([[-1.0, 1.0, 0.0], [-1.0, -1.0, 9.0]]) == pytest.approx(math.pi)
    assert canonical_azimuth([[2.0, -3.0, 0.0], [-2.0, 0.0, 1.0]]) == pytest.approx(-math.pi / 2)
    # The sum, not the mean of the directions: a far point outweighs two near ones.
    pts = [[10.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0]]
    assert canonical_azimuth(pts) == pytest.approx(math.atan2(2.0, 10.0))


def test_canonical_azimuth_without_a_horizontal_centroid_is_a_clear_error() -> None:
    with pytest.raises(GeometryError, match="centroid is at the origin"):
        canonical_azimuth([[1.0, 2.0, 0.0], [-1.0, -2.0, 3.0]])
    with pytest.raises(GeometryError, match="points_n3"):
        canonical_azimuth(np.zeros((4, 2)))


@given(st.integers(0, 2**16), st.floats(-10.0, 10.0))
def test_canonical_azimuth_turns_with_the_points(seed: int, theta: float) -> None:
    pts_n3 = _scan(seed)
    turned = canonical_azimuth(_turned(pts_n3, theta))
    assert _angle_diff(turned, canonical_azimuth(pts_n3) + theta) == pytest.approx(0.0, abs=1e-9)


def test_phase_offset_by_hand() -> None:
    # Centroid at 10 deg: 10 mod 5.625 = 4.375 deg; at -10 deg: 350 mod 5.625 = 1.25 deg.
    for deg, want in ((10.0, 4.375), (-10.0, 1.25), (2.0, 2.0), (365.0, 5.0)):
        a = math.radians(deg)
        pts = [[math.cos(a), math.sin(a), 0.0]]
        assert math.degrees(phase_offset(pts, STEP)) == pytest.approx(want, abs=1e-9)
    # A step that does not divide half a turn: a negative azimuth counts from a whole turn.
    a = math.radians(-10.0)
    want_rad = math.fmod(2 * math.pi + a, 0.3)
    assert phase_offset([[math.cos(a), math.sin(a), 0.0]], 0.3) == pytest.approx(want_rad,
                                                                                 abs=1e-12)


@pytest.mark.parametrize("step", [0.0, -STEP, float("nan")])
def test_phase_offset_needs_a_positive_step(step: float) -> None:
    with pytest.raises(GeometryError, match="step_rad: expected > 0"):
        phase_offset([[1.0, 0.0, 0.0]], step)


@given(st.integers(0, 2**16), st.floats(-10.0, 10.0),
       st.sampled_from([STEP, STEP / 4, 2 * math.pi / 42]))
def test_phase_offset_lies_in_one_step_and_moves_with_the_turn(
        seed: int, theta: float, step: float) -> None:
    pts_n3 = _scan(seed)
    delta = phase_offset(pts_n3, step)
    assert 0.0 <= delta < step
    moved = phase_offset(_turned(pts_n3, theta), step)
    # The offsets differ by the turn, modulo one step (either side of a wrap): for steps
    # that divide the whole turn, as every grid's do.
    gap = math.remainder(moved - delta - theta, step)
    assert gap == pytest.approx(0.0, abs=1e-9)


def test_align_phase_returns_the_turn_it_applied() -> None:
    pts_n3 = _scan(3)
    aligned_n3, T_44 = align_phase(pts_n3, STEP)
    assert T_44.shape == (4, 4)
    np.testing.assert_allclose(T_44[:3, :3], rot_z(-phase_offset(pts_n3, STEP)), atol=0)
    np.testing.assert_array_equal(T_44[:3, 3], 0.0)
    np.testing.assert_array_equal(T_44[3], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(aligned_n3, pts_n3 @ T_44[:3, :3].T, atol=1e-12)
    # Heights are untouched; the aligned centroid sits on the grid.
    np.testing.assert_array_equal(aligned_n3[:, 2], pts_n3[:, 2])
    left = phase_offset(aligned_n3, STEP)
    assert min(left, STEP - left) < 1e-9


@given(st.integers(0, 2**16), st.floats(-7.0, 7.0))
def test_aligned_turned_scans_differ_by_whole_grid_steps(seed: int, theta: float) -> None:
    pts_n3 = _scan(seed)
    a_n3, _ = align_phase(pts_n3, STEP)
    b_n3, _ = align_phase(_turned(pts_n3, theta), STEP)
    turn = _angle_diff(canonical_azimuth(b_n3), canonical_azimuth(a_n3))
    k = round(turn / STEP)
    assert turn == pytest.approx(k * STEP, abs=1e-9)
    np.testing.assert_allclose(b_n3, _turned(a_n3, k * STEP), atol=1e-9)


def test_align_phase_of_no_points_is_the_identity() -> None:
    empty = np.zeros((0, 3))
    aligned, T_44 = align_phase(empty, STEP)
    assert aligned.shape == (0, 3) and aligned is not empty
    np.testing.assert_array_equal(T_44, np.eye(4))


def test_align_phase_does_not_modify_its_input() -> None:
    pts_n3 = _scan(5)
    before = pts_n3.copy()
    align_phase(pts_n3, STEP)
    np.testing.assert_array_equal(pts_n3, before)


# ----------------------------------------------------------------------------- grids
def test_the_registry_holds_the_configured_kinds() -> None:
    assert tuple(GRIDS) == GRID_KINDS == ("cylindrical", "cartesian")
    assert GRIDS["cylindrical"].cyclic and not GRIDS["cartesian"].cyclic
    with pytest.raises(dataclasses.FrozenInstanceError):
        GRIDS["cartesian"].cyclic = True  # type: ignore[misc]
    for name in GRID_KINDS:
        grid = get_grid(ProjectionConfig(grid=name))
        assert grid is GRIDS[name] and grid.name == name


@pytest.mark.parametrize("voxel, max_range, want", [
    (0.2, 100.0, 100.0), (0.3, 100.0, 334 * 0.3), (0.3, 30.0, 100 * 0.3), (0.7, 10.0, 15 * 0.7),
])
def test_cartesian_offset_is_a_whole_number_of_voxels_past_the_range(
        voxel: float, max_range: float, want: float) -> None:
    proj = ProjectionConfig(voxel_size=voxel, max_range=max_range, grid="cartesian")
    offset = cartesian_offset_m(proj)
    assert offset == pytest.approx(want, rel=1e-12)
    assert offset >= max_range - 1e-9
    assert offset / voxel == pytest.approx(round(offset / voxel), abs=1e-9)


@pytest.mark.parametrize("voxel, max_range", [(0.2, 100.0), (0.3, 100.0), (0.7, 10.0)])
def test_cartesian_indices_are_non_negative_and_never_wrap(voxel: float, max_range: float) -> None:
    proj = ProjectionConfig(voxel_size=voxel, max_range=max_range, grid="cartesian")
    grid = get_grid(proj)
    # The corners of the range's square, just inside it: the extreme indices of any scan.
    r = max_range * (1 - 1e-9)
    corners_n3 = np.array([[x, y, 0.0] for x in (-r, r) for y in (-r, r)])
    idx_n3 = np.floor(grid.project(corners_n3, proj) / voxel)
    assert idx_n3[:, :2].min() >= 0
    period = grid.period(proj)
    assert period == 2 * math.ceil(max_range / voxel) + 1
    assert idx_n3[:, 0].max() < period  # the voxelizer's modulo leaves it unchanged


@given(st.integers(0, 2**16))
def test_both_grids_recover_what_they_project(seed: int) -> None:
    pts_n3 = _scan(seed)
    for name in GRID_KINDS:
        proj = ProjectionConfig(voxel_size=0.3, azimuth_bins=672, grid=name)
        grid = get_grid(proj)
        back_n3 = grid.recover(grid.project(pts_n3, proj), proj)
        np.testing.assert_allclose(back_n3, pts_n3, atol=1e-9)


def test_the_cylindrical_grid_is_the_spatial_transformation() -> None:
    proj = ProjectionConfig(voxel_size=0.3, azimuth_bins=672)
    grid = GRIDS["cylindrical"]
    pts_n3 = _scan(7)
    np.testing.assert_array_equal(grid.project(pts_n3, proj), project(pts_n3, proj.scale))
    q_n3 = project(pts_n3, proj.scale)
    np.testing.assert_array_equal(grid.recover(q_n3, proj), unproject(q_n3, proj.scale))
    assert grid.period(proj) == 672
    np.testing.assert_array_equal(grid.radial_height(q_n3, proj), q_n3[:, 1:3])


def test_the_cartesian_features_are_horizontal_range_and_height() -> None:
    proj = ProjectionConfig(voxel_size=0.2, max_range=50.0, grid="cartesian")
    grid = GRIDS["cartesian"]
    pts_n3 = np.array([[3.0, 4.0, 1.5], [-6.0, 8.0, -2.0], [0.0, -1.0, 0.25]])
    v_n3 = grid.project(pts_n3, proj)
    np.testing.assert_allclose(v_n3, pts_n3 + np.array([50.0, 50.0, 0.0]), atol=1e-12)
    np.testing.assert_allclose(grid.radial_height(v_n3, proj),
                               [[5.0, 1.5], [10.0, -2.0], [1.0, 0.25]], atol=1e-12)
    # The projection copies: its input is not shifted in place.
    np.testing.assert_array_equal(pts_n3[0], [3.0, 4.0, 1.5])


@pytest.mark.parametrize("name", GRID_KINDS)
@pytest.mark.parametrize("stride", [1, 4, 16])
def test_voxel_points_are_the_recovered_voxel_centres(name: str, stride: int) -> None:
    proj = ProjectionConfig(voxel_size=0.3, azimuth_bins=672, grid=name)
    coords_k3 = np.array([[0, 0, 0], [stride * 5, stride * 100, -stride * 3],
                          [stride * 41, stride * 7, stride]])
    centres_k3 = (coords_k3 + stride / 2.0) * 0.3
    want = get_grid(proj).recover(centres_k3, proj)
    np.testing.assert_allclose(voxel_points(coords_k3, stride, proj), want, atol=1e-12)
    # A point projected into a voxel lands within half a voxel diagonal of its centre.
    pts_n3 = _scan(11)
    grid = get_grid(proj)
    coords_n3 = np.floor(grid.project(pts_n3, proj) / 0.3).astype(np.int64)
    near_n3 = voxel_points(coords_n3, 1, proj)
    if name == "cartesian":
        assert np.abs(near_n3 - pts_n3).max() <= 0.15 + 1e-9
    else:
        q_near, q_pts = project(near_n3, proj.scale), project(pts_n3, proj.scale)
        dq = np.abs(q_near - q_pts)
        dq[:, 0] = np.minimum(dq[:, 0], 672 * 0.3 - dq[:, 0])
        assert dq.max() <= 0.15 + 1e-9
