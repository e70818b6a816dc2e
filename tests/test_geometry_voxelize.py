"""Voxelization: one representative per voxel, cyclic azimuth, order independence (speed:
benchmarks/bench_voxelize.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.config import ProjectionConfig
from leader.errors import GeometryError
from leader.geometry.cylindrical import project, unproject
from leader.geometry.se3 import rot_z
from leader.geometry.voxelize import voxel_centres, voxel_indices, voxelize

CFG = ProjectionConfig()
DELTA, L, SCALE = CFG.voxel_size, CFG.azimuth_bins, CFG.scale


def _tied_points(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Projected points on a coarse lattice (many exact distance ties), duplicates included."""
    rng = np.random.default_rng(seed)
    lattice = rng.integers([-2048, 4, -20], [2048, 60, 40], size=(n, 3)) * (DELTA / 4)
    lattice[:, 0] = np.clip(lattice[:, 0], -np.pi * SCALE + 1e-9, np.pi * SCALE)
    pts = np.vstack([lattice, lattice[: n // 5]])  # exact duplicates ...
    attr = rng.integers(0, 4, size=len(pts)).astype(np.float64)  # ... with differing attributes
    return pts, attr


def _assert_same_grid(a, b, attr_a, attr_b) -> None:
    for name in ("coords_m3", "values_m3", "counts_m"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.gather(attr_a), b.gather(attr_b))


@given(seed=st.integers(0, 2**32 - 1), reduce=st.sampled_from(["nearest", "mean"]))
def test_output_is_independent_of_input_order(seed: int, reduce: str) -> None:
    pts, attr = _tied_points(seed, 400)
    ref = voxelize(pts, DELTA, L, reduce, tiebreak_nk=attr)
    for k in range(3):
        perm = np.random.default_rng(seed + k + 1).permutation(len(pts))
        out = voxelize(pts[perm], DELTA, L, reduce, tiebreak_nk=attr[perm])
        _assert_same_grid(ref, out, attr, attr[perm])
        if reduce == "nearest":  # the same rows are kept
            assert np.array_equal(pts[perm][out.point_index_m], pts[ref.point_index_m])


@given(seed=st.integers(0, 2**32 - 1))
def test_one_point_per_voxel_and_consistent_bookkeeping(seed: int) -> None:
    pts, attr = _tied_points(seed, 300)
    grid = voxelize(pts, DELTA, L, "nearest", tiebreak_nk=attr)
    assert grid.coords_m3.dtype == np.int64 and grid.values_m3.dtype == np.float64
    assert len(np.unique(grid.coords_m3, axis=0)) == grid.num_voxels
    keys = np.floor(pts / DELTA).astype(np.int64)
    keys[:, 0] %= L
    np.testing.assert_array_equal(grid.coords_m3[grid.inverse_n], keys)
    assert grid.counts_m.sum() == len(pts)
    np.testing.assert_array_equal(np.bincount(grid.inverse_n), grid.counts_m)
    assert np.all(np.diff(grid.inverse_n[grid.order_n]) >= 0)
    order = np.lexsort(grid.coords_m3.T[::-1])  # sorted by (azimuth, range, height)
    np.testing.assert_array_equal(order, np.arange(grid.num_voxels))


def _brute_force(pts: np.ndarray, attr: np.ndarray, reduce: str) -> dict:
    """Reference with a Python loop: voxel key -> (coords of kept point | mean, attribute)."""
    scaled = pts / DELTA
    frac = scaled - np.floor(scaled)
    dist = np.sum((frac - 0.5) ** 2, axis=1)
    groups: dict = {}
    for i in range(len(pts)):
        key = (int(np.floor(scaled[i, 0])) % L, *(int(v) for v in np.floor(scaled[i, 1:])))
        groups.setdefault(key, []).append(i)
    ref = {}
    for key, rows in groups.items():
        if reduce == "nearest":
            best = min(rows, key=lambda i: (dist[i], *_wrapped(pts[i]), attr[i]))
            ref[key] = (_wrapped(pts[best]), attr[best])
        else:
            ref[key] = (np.mean([_wrapped(pts[i]) for i in rows], axis=0), attr[rows].mean())
    return ref


def _wrapped(p: np.ndarray) -> tuple:
    shift = (int(np.floor(p[0] / DELTA)) % L - int(np.floor(p[0] / DELTA))) * DELTA
    return (p[0] + shift, p[1], p[2])


@pytest.mark.parametrize("reduce", ["nearest", "mean"])
def test_matches_brute_force_reference(reduce: str) -> None:
    pts, attr = _tied_points(7, 300)
    pts = np.vstack([pts, np.random.default_rng(1).uniform([-300, 1, -3], [300, 10, 3], (300, 3))])
    attr = np.append(attr, np.arange(300.0))
    grid = voxelize(pts, DELTA, L, reduce, tiebreak_nk=attr)
    ref = _brute_force(pts, attr, reduce)
    assert len(ref) == grid.num_voxels
    got_attr = grid.gather(attr)
    for m, key in enumerate(map(tuple, grid.coords_m3)):
        np.testing.assert_allclose(grid.values_m3[m], ref[key][0], rtol=0, atol=1e-12)
        assert got_attr[m] == pytest.approx(ref[key][1], abs=1e-12)


def test_azimuth_indices_wrap_into_range_at_the_seam() -> None:
    eps = 1e-12
    cart = np.array([[-10.0, 0.0, 0.0], [-10.0, -0.0, 0.0], [-10.0, eps, 0.1], [-10.0, -eps, 0.1],
                     [-10.0, -0.01, 0.2], [10.0, 0.0, 0.0]])  # fmt: skip
    proj = project(cart, SCALE)
    for reduce in ("nearest", "mean"):
        grid = voxelize(proj, DELTA, L, reduce)
        assert np.all((grid.coords_m3[:, 0] >= 0) & (grid.coords_m3[:, 0] < L))
        # the wrapped azimuth of each representative lies inside its own voxel
        lo, hi = grid.coords_m3[:, 0] * DELTA, (grid.coords_m3[:, 0] + 1) * DELTA
        assert np.all((grid.values_m3[:, 0] >= lo - 1e-9) & (grid.values_m3[:, 0] <= hi + 1e-9))


def _points_away_from_boundaries(seed: int, n_voxels: int) -> np.ndarray:
    """Projected points >= 5 % of a voxel away from every voxel boundary, several per voxel.

    A yaw by whole bins shifts the azimuth by exactly k * delta only up to float rounding
    (~1e-13 m here), so a point within rounding of a boundary could change voxel: such points
    are kept out, as are near-ties of the distance to the centre (random fractions make them
    vanishingly unlikely).
    """
    rng = np.random.default_rng(seed)
    cells = rng.integers([-L // 2, 10, -10], [L // 2, 400, 40], size=(n_voxels, 3))
    cells = np.repeat(cells, rng.integers(1, 5, size=n_voxels), axis=0)
    frac = rng.uniform(0.05, 0.95, size=cells.shape)
    return (cells + frac) * DELTA


@given(seed=st.integers(0, 2**32 - 1), k=st.integers(-3 * L, 3 * L))
def test_yaw_by_whole_bins_shifts_azimuth_cyclically(seed: int, k: int) -> None:
    proj = _points_away_from_boundaries(seed, 300)
    cart = unproject(proj, SCALE)
    attr = np.random.default_rng(seed).uniform(0, 1, len(cart))
    a = voxelize(project(cart, SCALE), DELTA, L, "nearest", tiebreak_nk=attr)
    rotated = cart @ rot_z(k * 2 * np.pi / L).T
    b = voxelize(project(rotated, SCALE), DELTA, L, "nearest", tiebreak_nk=attr)
    shifted = a.coords_m3.copy()
    shifted[:, 0] = np.mod(shifted[:, 0] + k, L)
    order = np.lexsort(shifted.T[::-1])
    np.testing.assert_array_equal(b.coords_m3, shifted[order])
    np.testing.assert_allclose(b.values_m3[:, 1:], a.values_m3[order, 1:], atol=1e-9)
    np.testing.assert_array_equal(b.gather(attr), a.gather(attr)[order])


def test_voxel_centres_formula_and_inside_voxel() -> None:
    coords = np.array([[0, 0, 0], [1023, 5, -3], [16, 32, -16]])
    np.testing.assert_allclose(voxel_centres(coords, 0.2), (coords + 0.5) * 0.2, rtol=0)
    np.testing.assert_allclose(voxel_centres(coords, 0.2, stride=16), (coords + 8) * 0.2, rtol=0)
    assert voxel_centres(coords, 0.2).dtype == np.float64
    np.testing.assert_array_equal(np.floor(voxel_centres(coords, 0.2) / 0.2), coords)


def test_empty_input_and_errors() -> None:
    grid = voxelize(np.zeros((0, 3)), DELTA, L, "mean")
    assert grid.num_voxels == 0 and grid.coords_m3.shape == (0, 3)
    with pytest.raises(GeometryError, match="reduce"):
        voxelize(np.zeros((1, 3)), DELTA, L, "median")
    with pytest.raises(GeometryError, match="proj_n3"):
        voxelize(np.zeros((1, 2)), DELTA, L)
    with pytest.raises(GeometryError, match="tiebreak_nk"):
        voxelize(np.zeros((2, 3)), DELTA, L, tiebreak_nk=np.zeros(3))
    with pytest.raises(GeometryError, match="values_nk"):
        voxelize(np.zeros((2, 3)), DELTA, L).gather(np.zeros(5))


# ----------------------------------------------------------------------------- round five
# Mutation testing (tests/README.md) found the composite sort key, the gathers of "mean" grids
# and several guards unpinned: the cases below reach each of them.

def _cloud(seed: int, lo: tuple, hi: tuple, n: int = 250) -> tuple[np.ndarray, np.ndarray]:
    """Uniform projected points in a box, a fifth of them duplicated with other attributes."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(lo, hi, (n, 3))
    pts = np.vstack([pts, pts[: n // 5]])
    return pts, rng.integers(0, 3, len(pts)).astype(np.float64)


# Index ranges that start far from 0 (range and height), negative heights, a thin shell: the
# mixed-radix key must subtract each axis's minimum and use each axis's own span.
BOXES = {
    "far range": ((-300.0, 50.0, -0.5), (300.0, 52.0, 0.5)),
    "high": ((-300.0, 1.0, 40.0), (300.0, 3.0, 45.0)),
    "deep": ((-300.0, 20.0, -30.0), (300.0, 24.0, -25.0)),
    "heights above ranges": ((-5.0, 1.0, 80.0), (5.0, 2.0, 81.0)),
}
# Dense boxes: every voxel of a few neighbouring azimuth bins is occupied, so a key that
# mixes up the axes' offsets or spans makes two voxels collide.
DENSE = {
    "dense far range": ((0.0, 50.0, 0.05), (5.0, 52.0, 0.15)),
    "dense high": ((0.0, 1.0, 40.0), (5.0, 1.5, 41.0)),
    "dense deep": ((0.0, 20.0, -3.0), (5.0, 20.4, -1.0)),
    "dense negative range": ((0.0, -12.0, 0.05), (5.0, -10.0, 0.15)),  # any projected input
}


@pytest.mark.parametrize("box", [*BOXES, *DENSE])
@pytest.mark.parametrize("reduce", ["nearest", "mean"])
def test_matches_brute_force_where_indices_start_far_from_zero(box: str, reduce: str) -> None:
    pts, attr = _cloud(3, *{**BOXES, **DENSE}[box], n=250 if box in BOXES else 1500)
    grid = voxelize(pts, DELTA, L, reduce, tiebreak_nk=attr)
    ref = _brute_force(pts, attr, reduce)
    assert len(ref) == grid.num_voxels
    np.testing.assert_array_equal(np.bincount(grid.inverse_n), grid.counts_m)
    order = np.lexsort(grid.coords_m3.T[::-1])  # sorted by (azimuth, range, height)
    np.testing.assert_array_equal(order, np.arange(grid.num_voxels))
    got_attr = grid.gather(attr)
    for m, key in enumerate(map(tuple, grid.coords_m3)):
        np.testing.assert_allclose(grid.values_m3[m], ref[key][0], rtol=0, atol=1e-12)
        assert got_attr[m] == pytest.approx(ref[key][1], abs=1e-12)


def test_mean_gather_of_several_columns_and_of_no_voxels() -> None:
    pts, _ = _cloud(4, (-10.0, 1.0, -1.0), (10.0, 2.0, 1.0), 60)
    feats_n2 = np.random.default_rng(4).normal(size=(len(pts), 2))
    grid = voxelize(pts, DELTA, L, "mean")
    got_m2 = grid.gather(feats_n2)
    assert got_m2.shape == (grid.num_voxels, 2) and got_m2.dtype == np.float64
    for m in range(grid.num_voxels):
        np.testing.assert_allclose(got_m2[m], feats_n2[grid.inverse_n == m].mean(axis=0),
                                   atol=1e-12)
    one = voxelize(np.array([[0.01, 1.01, 0.01], [0.02, 1.02, 0.02]]), DELTA, L, "mean")
    assert one.num_voxels == 1
    np.testing.assert_allclose(one.gather(np.array([[1.0, 2.0], [3.0, 6.0]])), [[2.0, 4.0]])
    empty = voxelize(np.zeros((0, 3)), DELTA, L, "mean")
    assert empty.values_m3.shape == (0, 3) and empty.point_index_m is None
    out = empty.gather(np.zeros((0, 2)))
    assert out.shape == (0, 2) and out.dtype == np.float64
    empty_nearest = voxelize(np.zeros((0, 3)), DELTA, L, "nearest")
    assert empty_nearest.point_index_m is not None and empty_nearest.point_index_m.shape == (0,)
    assert empty_nearest.gather(np.zeros((0, 2))).shape == (0, 2)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("spread", ["composite key", "full lexsort"])
def test_an_exact_distance_tie_keeps_the_smaller_coordinate(axis: int, spread: str) -> None:
    # Two points mirrored about their voxel's centre along one axis (equal distance, equal
    # attribute): the documented tie rule keeps the lexicographically smaller one, in either
    # input order, whichever sort the index span selects. A binary voxel size makes the tie
    # exact in floating point.
    delta = 0.25
    centre = np.array([10.5, 20.5, 3.5]) * delta
    offset = np.zeros(3)
    offset[axis] = 0.25 * delta
    pair = np.array([centre + offset, centre - offset])
    extra = np.array([[0.0, 0.0, 0.0]])
    if spread == "full lexsort":  # L x 2^19 x 2^19 voxel keys: more than 46 bits
        extra = np.array([[(L - 0.5) * delta, 2**19 * delta, 2**19 * delta]])
    for order in ([0, 1], [1, 0]):
        pts = np.vstack([pair[order], extra])
        grid = voxelize(pts, delta, L, "nearest", tiebreak_nk=np.zeros(len(pts)))
        m = int(grid.inverse_n[0])
        assert grid.counts_m[m] == 2
        np.testing.assert_array_equal(grid.values_m3[m], centre - offset)


@pytest.mark.parametrize("spread", ["composite key", "full lexsort"])
def test_a_tie_goes_by_x_first_then_y_then_z(spread: str) -> None:
    # Equal distances from the centre, the axes disagreeing: A has the smaller x, B the
    # smaller y and z. The rule's order of columns keeps A.
    delta = 0.25
    centre = np.array([10.5, 20.5, 3.5]) * delta
    a = centre + np.array([-0.25, 0.125, 0.125]) * delta
    b = centre + np.array([0.25, -0.125, -0.125]) * delta
    far = [[0.0, 0.0, 0.0]] if spread == "composite key" else [[(L - 0.5) * delta,
                                                                2**19 * delta, 2**19 * delta]]
    for pair in ([a, b], [b, a]):
        pts = np.vstack([pair, far])
        grid = voxelize(pts, delta, L, "nearest", tiebreak_nk=np.zeros(3))
        np.testing.assert_array_equal(grid.values_m3[grid.inverse_n[0]], a)


def test_a_point_on_a_voxel_corner_stays_in_its_voxel() -> None:
    # A point on the corner (frac 0: the farthest a point can be from the centre, primary = 1)
    # beside a point at the exact centre of the next voxel up: two voxels, sorted.
    delta = 0.25
    corner = np.array([10.0, 20.0, 4.0]) * delta
    centre_above = np.array([10.5, 20.5, 5.5]) * delta
    for pts in ([corner, centre_above], [centre_above, corner]):
        grid = voxelize(np.array(pts), delta, L, "nearest")
        assert grid.coords_m3.tolist() == [[10, 20, 4], [10, 20, 5]]
        np.testing.assert_array_equal(grid.values_m3, [corner, centre_above])


def test_the_full_lexsort_path_is_order_independent_and_exact() -> None:
    pts, attr = _tied_points(11, 200)
    # the last azimuth bin at 2^19 range and height bins: more than 46 bits of voxel key
    pts = np.vstack([pts, [[(L - 0.5) * DELTA, 2**19 * DELTA, 2**19 * DELTA]]])
    attr = np.append(attr, 0.0)
    ref = voxelize(pts, DELTA, L, "nearest", tiebreak_nk=attr)
    brute = _brute_force(pts, attr, "nearest")
    for m, key in enumerate(map(tuple, ref.coords_m3)):
        np.testing.assert_allclose(ref.values_m3[m], brute[key][0], rtol=0, atol=1e-12)
    for k in range(3):
        perm = np.random.default_rng(k).permutation(len(pts))
        out = voxelize(pts[perm], DELTA, L, "nearest", tiebreak_nk=attr[perm])
        _assert_same_grid(ref, out, attr, attr[perm])


def test_index_ranges_past_the_key_bits_are_a_clear_error() -> None:
    # 3 * 2^19 azimuth bins x 2^21 x 2^21 = 1.5 * 2^62 voxel keys: refused (2^62 is the bound).
    bins, far = 3 * 2**19, (2**21 - 1) * DELTA
    pts = np.array([[0.0, 0.0, 0.0], [0.0, far, far]])
    with pytest.raises(GeometryError, match="voxel index range too large"):
        voxelize(pts, DELTA, bins)
    near = (2**20 - 1) * DELTA  # a quarter of the keys: fine
    grid = voxelize(np.array([[0.0, 0.0, 0.0], [0.0, near, near]]), DELTA, bins)
    assert grid.num_voxels == 2


def test_coordinates_beyond_exact_floats_are_a_clear_error() -> None:
    with pytest.raises(GeometryError, match="coordinates too large"):
        voxelize(np.array([[0.0, 2.0**53 * DELTA, 0.0]]), DELTA, L)
    with pytest.raises(GeometryError, match="coordinates too large"):
        voxel_indices(np.array([[-(2.0**52) * DELTA, 1.0, 0.0]]), DELTA, L)


def test_a_point_just_below_a_boundary_stays_inside_its_voxel() -> None:
    keys_n3, frac_n3, raw_n = voxel_indices(np.array([[-1e-20, -1e-20, 0.5 * DELTA]]), DELTA, L)
    assert keys_n3.tolist() == [[L - 1, -1, 0]] and raw_n.tolist() == [-1]
    assert np.all(frac_n3 < 1.0) and np.all(frac_n3 >= 0.0)
    assert frac_n3[0, 2] == pytest.approx(0.5)


@pytest.mark.parametrize("size", [0.0, -0.2, np.inf, np.nan])
def test_voxel_size_must_be_finite_and_positive(size: float) -> None:
    with pytest.raises(GeometryError, match="voxel_size: expected a finite value > 0"):
        voxelize(np.ones((1, 3)), size, L)


def test_one_azimuth_bin_is_allowed() -> None:
    grid = voxelize(np.array([[0.05, 1.0, 0.0], [7.3, 1.0, 0.0], [-3.1, 2.0, 0.0]]), DELTA, 1)
    assert grid.coords_m3[:, 0].tolist() == [0, 0] and grid.counts_m.tolist() == [2, 1]


@pytest.mark.parametrize("bins", [0, -4, 2.5])
def test_azimuth_bins_must_be_a_positive_integer(bins: float) -> None:
    with pytest.raises(GeometryError, match="azimuth_bins: expected a positive integer"):
        voxelize(np.ones((1, 3)), DELTA, bins)  # type: ignore[arg-type]


@pytest.mark.parametrize("coords", [np.zeros(3), np.zeros((2, 2)), np.zeros((2, 4))])
def test_voxel_centres_need_m_by_3_coordinates(coords: np.ndarray) -> None:
    with pytest.raises(GeometryError, match=r"coords_m3: expected shape \(M, 3\)"):
        voxel_centres(coords, DELTA)


def test_voxel_grids_are_frozen() -> None:
    grid = voxelize(np.ones((2, 3)), DELTA, L)
    with pytest.raises(dataclasses.FrozenInstanceError):
        grid.reduce = "mean"  # type: ignore[misc]
