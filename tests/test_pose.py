"""Acceptance tests of the pose solvers (paper eq. ransac): accuracy, equivariance, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import PoseError
from leader.geometry.se3 import (
    invert,
    make_pose,
    pose_error,
    pose_from_xyzrpy,
    random_pose,
    rot_z,
    transform,
)
from leader.pose import (
    SOLVERS,
    RansacParams,
    RefineParams,
    SC2PCRParams,
    kabsch,
    refine_pose,
    sc2pcr,
    solve_pose,
)
from leader.pose.synthetic import Correspondences, make_correspondences

METHODS = sorted(SOLVERS)
seeds = st.integers(0, 2**32 - 1)


def copied_scene(rng: np.random.Generator, n: int, copy_ratio: float, uniform_ratio: float,
                 noise: float = 0.02) -> Correspondences:
    """Structured outliers: ``copy_ratio`` of the points are matched to a second copy of the
    scene placed wrongly (5-20 m off and turned 17-143 deg about z), a consistent rival pose,
    and ``uniform_ratio`` to uniform points; the true pose keeps the rest."""
    c = make_correspondences(rng, n, uniform_ratio, noise=noise)
    offset = rng.uniform(5.0, 20.0, 2) * rng.choice([-1.0, 1.0], 2)
    T_wrong = c.T_gt_44 @ make_pose(rot_z(rng.uniform(0.3, 2.5)), [*offset, 0.0])
    idx = rng.choice(np.flatnonzero(c.inlier_n), round(copy_ratio * n), replace=False)
    world = c.world_n3.copy()
    world[idx] = transform(T_wrong, c.local_n3[idx]) + rng.normal(0.0, noise, (len(idx), 3))
    inlier = c.inlier_n.copy()
    inlier[idx] = False
    return Correspondences(c.local_n3, world, c.T_gt_44, inlier)


@pytest.mark.parametrize("method", METHODS)
@given(seed=seeds, n=st.integers(100, 600), outlier_ratio=st.floats(0.0, 0.7))
def test_recovers_random_pose(method: str, seed: int, n: int, outlier_ratio: float) -> None:
    rng = np.random.default_rng(seed)
    c = make_correspondences(rng, n, outlier_ratio, noise=0.02, translation_scale=100.0)
    T_44 = solve_pose(c.local_n3, c.world_n3, method)
    t_err, r_err = pose_error(T_44, c.T_gt_44)
    assert T_44.dtype == np.float64 and T_44.shape == (4, 4)
    # Measured max over 40 seeds (n 100-600, 0-70 % outliers, 2 cm noise): 4.8 mm / 0.028 deg;
    # the bounds are 10x that, far below the metres of a wrong hypothesis.
    assert t_err < 0.05 and r_err < 0.2, (t_err, r_err)


@pytest.mark.parametrize("method", METHODS)
@given(seed=seeds, copy_ratio=st.floats(0.2, 0.4))
def test_recovers_pose_against_a_wrongly_placed_copy(method: str, seed: int,
                                                     copy_ratio: float) -> None:
    """Structured outliers: up to 40 % of the matches agree on a rival pose (a second copy of
    the scene 5-20 m off), 10 % are uniform; the true pose has the rest (>= 50 %)."""
    rng = np.random.default_rng(seed)
    c = copied_scene(rng, 400, copy_ratio, 0.1)
    t_err, r_err = pose_error(solve_pose(c.local_n3, c.world_n3, method), c.T_gt_44)
    # Measured max over 30 seeds: 4.1 mm / 0.017 deg (the rival pose is >= 5 m away).
    assert t_err < 0.05 and r_err < 0.2, (t_err, r_err)


@pytest.mark.parametrize("method", METHODS)
def test_five_cm_noise_half_outliers(method: str) -> None:
    """The brief's refinement target: 5 cm noise, 50% outliers, a scan-sized problem."""
    c = make_correspondences(np.random.default_rng(7), 420, 0.5, noise=0.05)
    t_err, r_err = pose_error(solve_pose(c.local_n3, c.world_n3, method), c.T_gt_44)
    assert t_err < 0.05 and r_err < 0.2, (t_err, r_err)


def test_refinement_nears_the_oracle_fit() -> None:
    """With the added IRLS step the mean error is close to that of a least-squares fit to the
    true inliers; the public SC2-PCR (best 20-point hypothesis, refine disabled) is worse."""
    rng = np.random.default_rng(11)
    errs: dict[str, list] = {"oracle": [], "raw": [], "refined": []}
    raw_params = SC2PCRParams(refine=RefineParams(enabled=False))
    for _ in range(10):
        c = make_correspondences(rng, 400, 0.5, noise=0.05)
        fits = {
            "oracle": kabsch(c.local_n3[c.inlier_n], c.world_n3[c.inlier_n]),
            "raw": solve_pose(c.local_n3, c.world_n3, params=raw_params),
            "refined": solve_pose(c.local_n3, c.world_n3),
        }
        for name, T_44 in fits.items():
            errs[name].append(pose_error(T_44, c.T_gt_44))
    oracle, raw, refined = (np.mean(errs[k], axis=0) for k in ("oracle", "raw", "refined"))
    assert np.all(refined < 1.35 * oracle), (refined, oracle)
    assert np.all(refined < 0.8 * raw), (refined, raw)


def _check_equivariance(c: Correspondences, method: str, rng: np.random.Generator) -> None:
    """solve(T1 src, T2 dst) = T2 solve(src, dst) T1^-1."""
    T1, T2 = random_pose(rng, 50.0), random_pose(rng, 50.0)
    T_a = solve_pose(transform(T1, c.local_n3), transform(T2, c.world_n3), method)
    T_b = T2 @ solve_pose(c.local_n3, c.world_n3, method) @ invert(T1)
    # Measured max over 30 seeds at 60-70 % uniform outliers: 3.3e-13, with a rival copy
    # 6.1e-13; 1e-6 leaves room for the refinement stopping at a pose change of 1e-9 of the
    # point spread (tens of metres here), where two runs may stop one iteration apart.
    np.testing.assert_allclose(T_a, T_b, atol=1e-6, rtol=0)


@pytest.mark.parametrize("method", METHODS)
@given(seed=seeds, outlier_ratio=st.floats(0.0, 0.7))
def test_rigid_equivariance(method: str, seed: int, outlier_ratio: float) -> None:
    rng = np.random.default_rng(seed)
    _check_equivariance(make_correspondences(rng, 200, outlier_ratio, noise=0.02), method, rng)


@pytest.mark.parametrize("method", METHODS)
@given(seed=seeds, copy_ratio=st.floats(0.2, 0.4))
def test_rigid_equivariance_with_a_wrongly_placed_copy(method: str, seed: int,
                                                       copy_ratio: float) -> None:
    rng = np.random.default_rng(seed)
    _check_equivariance(copied_scene(rng, 400, copy_ratio, 0.1), method, rng)


@given(seed=seeds, outlier_ratio=st.floats(0.0, 0.7))
def test_sc2pcr_permutation_invariance(seed: int, outlier_ratio: float) -> None:
    rng = np.random.default_rng(seed)
    c = make_correspondences(rng, 300, outlier_ratio, noise=0.02)
    perm = rng.permutation(300)
    T_a = solve_pose(c.local_n3, c.world_n3, "sc2pcr")
    T_b = solve_pose(c.local_n3[perm], c.world_n3[perm], "sc2pcr")
    np.testing.assert_allclose(T_a, T_b, atol=1e-6, rtol=0)


def test_sc2pcr_stages_are_permutation_equivariant() -> None:
    """Compatibility matrices permute bit for bit; exact confidence ties (duplicated
    correspondences) are ordered by coordinates, not by input position."""
    rng = np.random.default_rng(5)
    c = make_correspondences(rng, 120, 0.5, noise=0.02)
    src, dst = np.vstack([c.local_n3, c.local_n3[:20]]), np.vstack([c.world_n3, c.world_n3[:20]])
    perm = rng.permutation(len(src))
    sc, hard = sc2pcr.compatibility_matrices(src, dst, 2.0)
    sc_p, hard_p = sc2pcr.compatibility_matrices(src[perm], dst[perm], 2.0)
    assert np.array_equal(sc_p, sc[np.ix_(perm, perm)])
    assert np.array_equal(hard_p, hard[np.ix_(perm, perm)])
    conf = np.round(np.linspace(1.0, 0.0, len(src)), 1)  # many exact ties
    seeds = sc2pcr.pick_seeds(src, dst, conf, 0.1, 30)
    seeds_p = sc2pcr.pick_seeds(src[perm], dst[perm], conf[perm], 0.1, 30)
    np.testing.assert_array_equal(perm[seeds_p], seeds)


def test_sc2_counts_are_exact_integers() -> None:
    """SC2's float32 count product equals the integer product of the 0/1 matrices, counts up
    to N included (a dense row against a dense matrix)."""
    rng = np.random.default_rng(3)
    hard_nn = (rng.random((700, 700)) < 0.4).astype(np.int8)
    hard_nn[0] = 1
    hard_nn[:, 0] = 1
    counts = sc2pcr.count_matmul(hard_nn[:50], hard_nn)
    exact = hard_nn[:50].astype(np.int64) @ hard_nn.astype(np.int64)
    assert counts[0].max() == 700
    np.testing.assert_array_equal(counts, exact)


def test_ransac_is_deterministic_given_seed() -> None:
    c = make_correspondences(np.random.default_rng(3), 300, 0.6, noise=0.02)
    p = RansacParams(seed=5, refine=RefineParams(enabled=False))
    T_a = solve_pose(c.local_n3, c.world_n3, "ransac", params=p)
    T_b = solve_pose(c.local_n3, c.world_n3, "ransac", params=p)
    T_c = solve_pose(c.local_n3, c.world_n3, "ransac", params=RansacParams(seed=6, refine=p.refine))
    assert np.array_equal(T_a, T_b)
    assert not np.array_equal(T_a, T_c)  # the seed drives the samples


def test_torch_inputs_accepted() -> None:
    c = make_correspondences(np.random.default_rng(4), 150, 0.3, noise=0.02)
    u = np.random.default_rng(0).random(150)
    T_np = solve_pose(c.local_n3, c.world_n3, reliability=u)
    T_t = solve_pose(torch.from_numpy(c.local_n3).float(), torch.from_numpy(c.world_n3),
                     reliability=torch.from_numpy(u))
    assert isinstance(T_t, np.ndarray) and T_t.dtype == np.float64
    assert pose_error(T_t, T_np)[0] < 1e-3  # float32 input rounding only


def test_cap_keeps_most_reliable() -> None:
    """Above max_correspondences SC2-PCR keeps the most reliable: here exactly the inliers."""
    c = make_correspondences(np.random.default_rng(8), 400, 0.7, noise=0.02)
    u = c.inlier_n.astype(float) + np.random.default_rng(1).random(400) * 0.1
    p = SC2PCRParams(max_correspondences=int(c.inlier_n.sum()), refine=RefineParams(False))
    T_44 = solve_pose(c.local_n3, c.world_n3, reliability=u, params=p)
    assert pose_error(T_44, c.T_gt_44)[0] < 0.05
    with pytest.raises(PoseError, match=r"only|collinear|agree"):
        # The least reliable = all outliers: no consistent pose remains.
        solve_pose(c.local_n3, c.world_n3, reliability=-u, params=p)


@pytest.mark.parametrize("method", METHODS)
def test_fewer_than_three_points(method: str) -> None:
    pts = np.random.default_rng(0).normal(size=(2, 3))
    with pytest.raises(PoseError, match="at least 3"):
        solve_pose(pts, pts, method)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("jitter", [0.0, 1e-7])
def test_collinear_points(method: str, jitter: float) -> None:
    rng = np.random.default_rng(0)
    line = np.outer(rng.uniform(-20, 20, 50), [0.3, -0.5, 0.8]) + rng.normal(0, jitter, (50, 3))
    with pytest.raises(PoseError, match="collinear"):
        solve_pose(line, line + 1.0, method)


def test_coincident_points() -> None:
    with pytest.raises(PoseError, match="coincide"):
        solve_pose(np.ones((10, 3)), np.zeros((10, 3)))


def test_collinear_inlier_set() -> None:
    """A spread source whose only consistent subset is a line: the pose is undetermined."""
    rng = np.random.default_rng(2)
    line = np.outer(rng.uniform(-20, 20, 40), [1.0, 0.0, 0.0])
    src = np.vstack([line, rng.uniform(-30, 30, (20, 3))])
    dst = np.vstack([line + np.array([0.0, 5.0, 0.0]), rng.uniform(-30, 30, (20, 3))])
    with pytest.raises(PoseError, match=r"inlier .* collinear"):
        solve_pose(src, dst, "ransac")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["local_xyz", "world_xyz"])
def test_non_finite_input(bad: float, which: str) -> None:
    pts = np.random.default_rng(0).normal(size=(20, 3))
    broken = pts.copy()
    broken[7, 1] = bad
    args = (broken, pts) if which == "local_xyz" else (pts, broken)
    with pytest.raises(PoseError, match=rf"{which}.*NaN or infinite.*index 7"):
        solve_pose(*args)


@pytest.mark.parametrize(
    ("src_shape", "dst_shape", "pattern"),
    [((20, 3), (19, 3), "shapes differ"), ((20, 2), (20, 2), r"expected shape \(N, 3\)"),
     ((20,), (20,), r"expected shape \(N, 3\)")],
)
def test_shape_errors(src_shape, dst_shape, pattern: str) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(PoseError, match=pattern):
        solve_pose(rng.normal(size=src_shape), rng.normal(size=dst_shape))


def test_argument_errors() -> None:
    pts = np.random.default_rng(0).normal(size=(20, 3))
    with pytest.raises(PoseError, match="unknown solver"):
        solve_pose(pts, pts, method="icp")
    with pytest.raises(PoseError, match="takes SC2PCRParams"):
        solve_pose(pts, pts, method="sc2pcr", params=RansacParams())
    with pytest.raises(PoseError, match=r"reliability: expected shape \(20,\)"):
        solve_pose(pts, pts, reliability=np.ones(19))
    with pytest.raises(PoseError, match="reliability: contains NaN"):
        solve_pose(pts, pts, reliability=np.full(20, np.nan))
    assert issubclass(PoseError, ValueError)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", [3, 4, 10])
def test_exact_on_small_noise_free_problems(method: str, n: int) -> None:
    rng = np.random.default_rng(n)
    T_44 = random_pose(rng, 50.0)
    src = rng.uniform(-20, 20, (n, 3))
    np.testing.assert_allclose(solve_pose(src, transform(T_44, src), method), T_44, atol=1e-9)


def test_params_validation() -> None:
    with pytest.raises(PoseError, match=r"SC2PCRParams.d_thre: expected a positive"):
        SC2PCRParams(d_thre=0.0)
    with pytest.raises(PoseError, match=r"SC2PCRParams.k2: expected <= k1"):
        SC2PCRParams(k1=10, k2=20)
    with pytest.raises(PoseError, match=r"RansacParams.confidence"):
        RansacParams(confidence=1.0)
    with pytest.raises(PoseError, match=r"RansacParams.max_iterations: expected an integer"):
        RansacParams(max_iterations=0)
    with pytest.raises(PoseError, match=r"RefineParams.noise_sigmas"):
        RefineParams(noise_sigmas=float("nan"))


@given(seed=seeds)
def test_refinement_fixed_point_is_start_independent(seed: int) -> None:
    """IRLS from the truth and from a start 0.5 m / ~1 deg off ends at the same pose and
    drops the outliers (zero weight)."""
    rng = np.random.default_rng(seed)
    c = make_correspondences(rng, 300, 0.5, noise=0.05)
    off = pose_from_xyzrpy(*rng.uniform(-0.3, 0.3, 3), *rng.uniform(-0.01, 0.01, 3))
    T_a, w_a = refine_pose(c.local_n3, c.world_n3, c.T_gt_44, 3.0)
    T_b, _ = refine_pose(c.local_n3, c.world_n3, c.T_gt_44 @ off, 3.0)
    np.testing.assert_allclose(T_a, T_b, atol=1e-7, rtol=0)
    assert (w_a[~c.inlier_n] > 0).mean() < 0.01


@pytest.mark.parametrize("method", METHODS)
def test_utm_magnitude_world_coordinates(method: str) -> None:
    """Oxford world points sit at UTM magnitudes (northing ~5.7e6 m): no precision loss."""
    c = make_correspondences(np.random.default_rng(9), 300, 0.5, noise=0.02)
    offset = np.array([6.2e5, 5.7357e6, -110.0])
    T_44 = solve_pose(c.local_n3, c.world_n3 + offset, method)
    T_gt = c.T_gt_44.copy()
    T_gt[:3, 3] += offset
    t_err, r_err = pose_error(T_44, T_gt)
    assert t_err < 0.05 and r_err < 0.2, (t_err, r_err)
    T_ref = solve_pose(c.local_n3, c.world_n3, method)
    np.testing.assert_allclose(T_44[:3, :3], T_ref[:3, :3], atol=1e-6)
