"""benchmarks/measure_pull.py: the part of the error that points to the nearest training scan."""

from __future__ import annotations

import numpy as np

from benchmarks.measure_pull import pull_components

TRAIN_M2 = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
TRUE_N2 = np.array([[10.0, 2.0], [0.5, -1.0]])  # 2 m and ~1.1 m beside the training drive


def test_a_pose_on_the_nearest_training_scan_is_pulled_the_whole_offset():
    pred_n2 = np.array([[10.0, 0.0], [0.0, 0.0]])
    dist_n, pull_n, across_n = pull_components(TRUE_N2, pred_n2, TRAIN_M2)
    np.testing.assert_allclose(dist_n, [2.0, np.hypot(0.5, 1.0)])
    np.testing.assert_allclose(pull_n, dist_n)
    np.testing.assert_allclose(across_n, 0.0, atol=1e-12)


def test_errors_across_or_away_from_the_training_scan():
    _, pull_n, across_n = pull_components(
        TRUE_N2[:1], np.array([[13.0, 2.0]]), TRAIN_M2)  # 3 m along the drive: no pull
    np.testing.assert_allclose((pull_n[0], across_n[0]), (0.0, 3.0), atol=1e-12)
    _, pull_n, across_n = pull_components(TRUE_N2[:1], np.array([[10.0, 3.0]]), TRAIN_M2)
    np.testing.assert_allclose((pull_n[0], across_n[0]), (-1.0, 0.0), atol=1e-12)  # pushed away
