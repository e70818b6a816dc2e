"""Voxelization: one representative per voxel, cyclic azimuth, order independence (speed:
benchmarks/bench_voxelize.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.config import ProjectionConfig
from leader.errors import GeometryError
from leader.geometry.cylindrical import project, unproject
from leader.geometry.se3 import rot_z
from leader.geometry.voxelize import voxel_centres, voxelize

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
