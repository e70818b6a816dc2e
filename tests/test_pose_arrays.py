"""Input validation of the pose solvers (leader.pose._arrays): spreads by hand, the
degeneracy thresholds on both sides, dtype and parameter checks."""

from __future__ import annotations

import numpy as np
import pytest

from leader.errors import PoseError
from leader.pose import RansacParams
from leader.pose._arrays import (
    COINCIDENT_TOL,
    COLLINEAR_TOL,
    as_points,
    check_spread,
    singular_spread,
)


def test_singular_spread_by_hand():
    """(+-a, 0, 0), (0, +-b, 0): RMS extents a / sqrt(2), b / sqrt(2), 0 about the centroid;
    weights move the centroid and reweight the extents."""
    a, b = 4.0, 1.0
    pts = np.array([[a, 0, 0], [-a, 0, 0], [0, b, 0], [0, -b, 0]]) + np.array([100.0, -50.0, 7.0])
    np.testing.assert_allclose(singular_spread(pts), [a / 2**0.5, b / 2**0.5, 0.0], atol=1e-12)
    # Weight only on the x pair: extent a along x alone, same centroid.
    w = np.array([3.0, 3.0, 0.0, 0.0])
    np.testing.assert_allclose(singular_spread(pts, w), [a, 0.0, 0.0], atol=1e-12)
    # Unequal weights on one axis: mean 2, so E[(x - 2)^2] = 0.75 * 4 + 0.25 * 36 = 12.
    line = np.array([[0.0, 0, 0], [8.0, 0, 0]])
    np.testing.assert_allclose(singular_spread(line, np.array([3.0, 1.0])),
                               [12**0.5, 0, 0], atol=1e-12)


def test_coincident_threshold_on_both_sides():
    rng = np.random.default_rng(0)
    unit = rng.normal(size=(20, 3))
    unit /= singular_spread(unit)[0]  # largest RMS extent 1 m
    check_spread(unit * 1e-2, "pts")  # a 1 cm cluster is a valid, small scene
    with pytest.raises(PoseError, match="coincide"):
        check_spread(unit * (0.5 * COINCIDENT_TOL), "pts")


def test_collinear_threshold_on_both_sides():
    """Ratio of the second to the first extent just above / below COLLINEAR_TOL, at a 10 m
    scale (the threshold is relative)."""
    t = np.linspace(-1, 1, 11)
    base = np.c_[t, np.zeros(11), np.zeros(11)]
    side = np.tile([1.0, -1.0], 6)[:11]
    for ratio, ok in ((2 * COLLINEAR_TOL, True), (0.5 * COLLINEAR_TOL, False)):
        pts = base.copy()
        pts[:, 1] = side * ratio * singular_spread(base)[0]
        pts *= 10.0
        got = singular_spread(pts)
        assert (got[1] / got[0] > COLLINEAR_TOL) == ok
        if ok:
            check_spread(pts, "pts")
        else:
            with pytest.raises(PoseError, match="collinear"):
                check_spread(pts, "pts")


def test_complex_and_non_numeric_points_are_refused():
    with pytest.raises(PoseError, match="real numbers"):
        as_points(np.ones((4, 3), dtype=complex), "src")
    with pytest.raises(PoseError, match="real numbers"):
        as_points(np.array([["a", "b", "c"]]), "src")


def test_counts_of_one_are_valid_parameters():
    RansacParams(max_iterations=1, batch_size=1)
    with pytest.raises(PoseError, match="max_iterations: expected an integer >= 1"):
        RansacParams(max_iterations=0)
