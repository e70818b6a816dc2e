"""The IRLS refinement's pieces by hand (leader.pose.refine): Tukey weights, the consistency
factor against an independent integral, the noise-driven threshold, and the 3-inlier limit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from leader.geometry.se3 import make_pose, random_pose, rot_z, transform
from leader.pose.refine import (
    RefineParams,
    _consistency,
    _next_threshold,
    refine_pose,
    tukey_weights,
)


def test_tukey_weights_hand_values():
    r = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    expected = [1.0, (1 - 1 / 4) ** 2, 0.0, 0.0, 0.0]  # c = 2
    np.testing.assert_allclose(tukey_weights(r, 2.0), expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("k", [2.0, 4.0, 6.0])
def test_consistency_factor_equals_the_integral(k):
    """kappa(k)^2 = E[w r^2] / (3 E[w]) for the Maxwell density r^2 exp(-r^2 / 2) on [0, k]."""
    dens = lambda r: r * r * np.exp(-0.5 * r * r)  # noqa: E731
    w = lambda r: (1 - (r / k) ** 2) ** 2  # noqa: E731
    num = integrate.quad(lambda r: w(r) * r * r * dens(r), 0, k)[0]
    den = integrate.quad(lambda r: w(r) * dens(r), 0, k)[0]
    assert _consistency(k) == pytest.approx(np.sqrt(num / (3 * den)), rel=1e-7)


def test_next_threshold_by_hand():
    """tau = clip(k sigma_hat, floor, threshold), sigma_hat = weighted RMS / (sqrt 3 kappa)."""
    p = RefineParams(noise_sigmas=4.0, min_threshold=1e-3)
    r = np.array([0.1, 0.2, 0.3, 0.4])
    w = np.array([1.0, 1.0, 0.5, 0.0])
    rms = np.sqrt((0.01 + 0.04 + 0.5 * 0.09) / (3 * 2.5))
    expected = 4.0 * rms / _consistency(4.0)
    assert _next_threshold(r, w, 10.0, p) == pytest.approx(expected, rel=1e-12)
    assert _next_threshold(r, w, 0.05, p) == 0.05  # capped at the current threshold
    assert _next_threshold(r * 1e-6, w, 10.0, p) == 1e-3  # floored


def _noisy_problem(n: int, seed: int = 3):
    rng = np.random.default_rng(seed)
    T = random_pose(rng, 20.0)
    src = rng.uniform(-10, 10, (n, 3))
    return src, transform(T, src) + rng.normal(0, 0.02, (n, 3)), T


def test_three_inliers_are_refined_and_two_are_not():
    """Exactly 3 correspondences under the threshold are enough to refine (the fit moves off
    the start); with 2 the start comes back unchanged, with weight 1 on each candidate."""
    src, dst, T = _noisy_problem(3)
    T0 = make_pose(rot_z(0.01), [0.05, 0.0, 0.0]) @ T
    T_ref, w = refine_pose(src, dst, T0, 5.0)
    assert not np.allclose(T_ref, T0, atol=1e-6) and np.count_nonzero(w) >= 2
    far = np.vstack([dst[:2], dst[2] + 100.0])
    T_two, w_two = refine_pose(src, far, T0, 5.0)
    assert T_two is T0
    np.testing.assert_array_equal(w_two, [1.0, 1.0, 0.0])


def test_disabled_refinement_returns_the_start_with_unit_weights():
    src, dst, T = _noisy_problem(20)
    dst[:5] += 50.0
    T_out, w = refine_pose(src, dst, T, 1.0, RefineParams(enabled=False))
    assert T_out is T
    np.testing.assert_array_equal(w, np.r_[np.zeros(5), np.ones(15)])


def test_threshold_floors_at_min_threshold_on_noise_free_data():
    """Noise-free inliers drive the threshold down to the 1 mm floor, so a correspondence
    0.5 m off ends with weight 0 (a floor of ~1 m would keep it)."""
    rng = np.random.default_rng(5)
    T = random_pose(rng, 20.0)
    src = rng.uniform(-10, 10, (30, 3))
    dst = transform(T, src)
    dst[0] += [0.5, 0.0, 0.0]
    T_ref, w = refine_pose(src, dst, T, 3.0)
    assert w[0] == 0.0 and np.all(w[1:] > 0.99)
    np.testing.assert_allclose(T_ref, T, atol=1e-9)
