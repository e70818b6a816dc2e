"""RANSAC's parts against hand-computed values: sampling, triangle shape, adaptive count."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from leader.errors import PoseError
from leader.geometry.se3 import random_pose, transform
from leader.pose import RansacParams, RefineParams, ransac


def test_triplets_are_distinct_and_uniform_over_ordered_triplets():
    n, count = 4, 240_000
    idx = ransac.draw_triplets(np.random.default_rng(0), n, count)
    assert idx.dtype == np.int64 and idx.shape == (count, 3)
    assert idx.min() == 0 and idx.max() == n - 1
    assert np.all((idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2]))
    keys, freq = np.unique(idx, axis=0, return_counts=True)
    assert {tuple(k) for k in keys.tolist()} == set(itertools.permutations(range(n), 3))
    # 24 ordered triplets, p = 1/24: the binomial std of a frequency is 4e-4; bound 5 std
    assert np.abs(freq / count - 1 / 24).max() < 2e-3


def test_well_shaped_thresholds_on_a_hand_triangle():
    # Right isosceles, legs 1: longest side^2 = 2, 2 * area = |e1 x e2| = 1 -> ratio 0.5.
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    assert ransac.well_shaped(tri, 0.49, 1e-3)[0]
    assert not ransac.well_shaped(tri, 0.5, 1e-3)[0]  # strict
    assert ransac.well_shaped(tri, 0.1, 1.41)[0]
    assert not ransac.well_shaped(tri, 0.1, math.sqrt(2.0) + 1e-12)[0]
    line = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]])
    assert not ransac.well_shaped(line, 1e-9, 1e-3)[0]
    # the longest side can be any of the three edges
    for perm in itertools.permutations(range(3)):
        assert ransac.well_shaped(tri[:, list(perm)], 0.49, 1e-3)[0]
        assert not ransac.well_shaped(tri[:, list(perm)], 0.51, 1e-3)[0]


def test_required_iterations_hand_values():
    # log(1 - 0.99) / log(1 - 0.5^3) = -4.60517 / -0.133531 = 34.487
    assert ransac.required_iterations(0.5, 0.99) == pytest.approx(34.487, abs=1e-3)
    assert ransac.required_iterations(1.0, 0.99) == 0.0
    assert ransac.required_iterations(0.0, 0.99) == math.inf
    assert ransac.required_iterations(0.1, 0.999) == pytest.approx(6904.3, abs=0.1)


def _count_draws(monkeypatch) -> list[int]:
    counts: list[int] = []
    real = ransac.draw_triplets

    def recording(rng, n, count):
        counts.append(count)
        return real(rng, n, count)

    monkeypatch.setattr(ransac, "draw_triplets", recording)
    return counts


def test_adaptive_stopping_after_one_batch_when_all_agree(monkeypatch):
    rng = np.random.default_rng(1)
    src = rng.uniform(-20, 20, (200, 3))
    T = random_pose(rng, 30.0)
    counts = _count_draws(monkeypatch)
    p = RansacParams(batch_size=64, refine=RefineParams(enabled=False))
    np.testing.assert_allclose(ransac.solve_ransac(src, transform(T, src), params=p), T,
                               atol=1e-9)
    assert counts == [64]  # w = 1: the required count is 0 after the first batch


def test_iterations_are_capped_in_batches(monkeypatch):
    rng = np.random.default_rng(2)
    src = rng.uniform(-20, 20, (300, 3))
    dst = transform(random_pose(rng, 30.0), src)
    dst[30:] = rng.uniform(-50, 50, (270, 3))  # 10 % inliers: ~6900 samples required
    counts = _count_draws(monkeypatch)
    p = RansacParams(max_iterations=600, batch_size=256, refine=RefineParams(enabled=False))
    ransac.best_hypothesis(src, dst, p)
    assert counts == [256, 256, 88]


def test_degenerate_samples_report_how_many_were_drawn():
    line = np.outer(np.linspace(-10, 10, 30), [1.0, 2.0, 0.5])
    p = RansacParams(max_iterations=500, batch_size=200)
    with pytest.raises(PoseError, match=r"ransac: all 500 samples were degenerate"):
        ransac.best_hypothesis(line, line + 1.0, p)


def test_squared_residuals_equal_the_direct_formula():
    """The (B, 15) x (15, N) expansion equals |R p + t - q|^2 computed point by point, also
    with world points at UTM magnitude (the centring keeps the cancellation small)."""
    from leader.pose import score

    rng = np.random.default_rng(3)
    src = rng.uniform(-40, 40, (50, 3))
    dst = rng.uniform(-40, 40, (50, 3)) + np.array([6.2e5, 5.7357e6, -110.0])
    T = np.stack([random_pose(rng, 30.0) for _ in range(4)])
    T[:, :3, 3] += np.array([6.2e5, 5.7357e6, -110.0])
    direct = np.stack([((src @ Tb[:3, :3].T + Tb[:3, 3] - dst) ** 2).sum(1) for Tb in T])
    got = score.squared_residuals(src, dst, T)
    # residuals 92..1.6e4 m^2; the direct formula itself rounds t ~ 5.7e6 m to ~1e-9 m, so the
    # two differ by up to 1.3e-7 m^2 (measured), i.e. ~1e-11 relative: bound 1e-9 relative
    np.testing.assert_allclose(got, direct, rtol=1e-9, atol=0)
    assert np.all(got >= 0)


def test_truncated_score_hand_values():
    from leader.pose import score

    r2 = np.array([[0.0, 1.0, 4.0, 9.0], [2.25, 2.25, 100.0, 0.0]])
    # tau = 3: 1 - r^2 / 9, clipped at 0 -> (1 + 8/9 + 5/9 + 0), (0.75 + 0.75 + 0 + 1)
    np.testing.assert_allclose(score.truncated_score(r2, 3.0), [1 + 8 / 9 + 5 / 9, 2.5],
                               rtol=1e-15)


def test_defaults_are_the_documented_ones():
    """The docstring's defaults: the public SC2-PCR inlier threshold (3 m), 10,000 samples at
    most in batches of 256, 99.9 % confidence, the degeneracy bounds, seed 0."""
    p = RansacParams()
    assert (p.inlier_threshold, p.max_iterations, p.confidence, p.batch_size) == (
        3.0, 10_000, 0.999, 256)
    assert (p.min_triangle_ratio, p.min_side, p.seed) == (0.01, 1e-3, 0)
    with pytest.raises(AttributeError):
        p.seed = 1  # frozen: one params object may be shared by many solves
    for confidence in (0.0, 1.0):
        with pytest.raises(PoseError, match=r"confidence: expected \(0, 1\)"):
            RansacParams(confidence=confidence)


def test_shape_bounds_are_strict_at_their_exact_values():
    line = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]])
    assert not ransac.well_shaped(line, 0.0, 1e-3)[0]  # area 0 is never > 0
    # Longest side exactly min_side (squared lengths 1, 0.5, 0.5: exact in binary) is rejected.
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.5, 0.0]]])
    assert ransac.well_shaped(tri, 0.01, 0.999)[0]
    assert not ransac.well_shaped(tri, 0.01, 1.0)[0]


def test_a_sample_must_be_well_shaped_in_both_frames():
    """A good local triangle whose world points are collinear is degenerate too."""
    src = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    dst = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])
    with pytest.raises(PoseError, match=r"ransac: all 60 samples were degenerate"):
        ransac.best_hypothesis(src, dst, RansacParams(max_iterations=60, batch_size=30))
    with pytest.raises(PoseError, match=r"degenerate"):
        ransac.best_hypothesis(dst, src, RansacParams(max_iterations=60, batch_size=30))


def test_adaptive_count_uses_the_inliers_within_the_threshold(monkeypatch):
    """50 exact correspondences, 20 at 2.7 m (inside tau = 3 m), 10 at 4 m and 20 far: the
    best hypothesis is the exact one, and its inlier ratio (r < tau) is 70 / 100."""
    rng = np.random.default_rng(4)
    src = rng.uniform(-20, 20, (100, 3))
    T = random_pose(rng, 30.0)
    dst = transform(T, src)
    unit = rng.normal(size=(100, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    dst[50:70] += 2.7 * unit[50:70]
    dst[70:80] += 4.0 * unit[70:80]
    dst[80:] += 50.0 * unit[80:]
    ratios: list[float] = []
    real = ransac.required_iterations
    monkeypatch.setattr(ransac, "required_iterations",
                        lambda w, c: ratios.append(w) or real(w, c))
    best = ransac.best_hypothesis(src, dst, RansacParams(batch_size=64))
    np.testing.assert_allclose(best, T, atol=1e-9)
    assert ratios[-1] == pytest.approx(0.7)
