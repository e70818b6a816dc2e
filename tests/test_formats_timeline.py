"""Pairing scan timestamps with a pose track (``leader.data.formats.timeline``).

The loaders used these through the format tests only; here the nearest-row pairing is checked
against a brute-force search (ties to the earlier row), and the interpolation against the SE(3)
interpolation of each interval, at the track's ends, on exact hits and at the gap bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from leader.data.formats import timeline
from leader.errors import FormatError
from leader.geometry import se3


def _track(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    ts = np.cumsum(rng.integers(5, 50, n)) + 1_000
    poses = np.stack([se3.pose_from_xyzrpy(*rng.normal(0, 10, 3), *rng.uniform(-3, 3, 3))
                      for _ in range(n)])
    return ts.astype(np.int64), poses


def _brute_nearest(ts: np.ndarray, q: np.ndarray) -> np.ndarray:
    # argmin returns the first minimum: ties go to the earlier row
    return np.array([int(np.argmin(np.abs(ts - t))) for t in q], dtype=np.int64)


@given(st.lists(st.integers(0, 400), min_size=1, max_size=12, unique=True),
       st.lists(st.integers(-50, 450), min_size=1, max_size=30))
def test_nearest_indices_match_a_brute_force_search(rows: list, queries: list) -> None:
    ts, q = np.array(sorted(rows), dtype=np.int64), np.array(queries, dtype=np.int64)
    got = timeline.nearest_indices(ts, q)
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, _brute_nearest(ts, q))


def test_nearest_indices_by_hand() -> None:
    ts = [10, 20, 40]
    # before the first, a tie (15: earlier row), exact hits, a tie (30), after the last
    q = [0, 15, 16, 20, 30, 31, 40, 99]
    assert timeline.nearest_indices(ts, q).tolist() == [0, 0, 1, 1, 1, 2, 2, 2]
    assert timeline.nearest_indices([10, 20], [14, 15, 16, 25]).tolist() == [0, 0, 1, 1]
    with pytest.raises(FormatError, match="track timestamps: expected a non-empty pose track"):
        timeline.nearest_indices([], [1])


def test_nearest_poses_return_the_rows_and_their_time_offsets() -> None:
    ts, poses = _track(4)
    q = np.array([ts[0] - 7, ts[1], ts[2] + 3, ts[3] + 11])
    got, dt = timeline.nearest_poses(ts, poses, q)
    np.testing.assert_array_equal(got, poses[[0, 1, 2, 3]])
    assert dt.tolist() == [7, 0, 3, 11]
    # max_dt: a query exactly max_dt away passes; one further names its index
    timeline.nearest_poses(ts, poses, q, max_dt=11)
    with pytest.raises(FormatError, match=r"nearest pose 11 away at query index 3"):
        timeline.nearest_poses(ts, poses, q, max_dt=10, source="gt.csv")


def test_interpolation_in_every_interval_matches_se3() -> None:
    ts, poses = _track(5, seed=1)
    rng = np.random.default_rng(2)
    for k in range(4):  # the first and the last interval included
        t = int(rng.integers(ts[k] + 1, ts[k + 1]))
        got = timeline.interpolate_poses(ts, poses, [t])[0]
        alpha = (t - ts[k]) / (ts[k + 1] - ts[k])
        want = se3.interpolate_poses_between(poses[k][None], poses[k + 1][None],
                                             np.array([alpha]))[0]
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_exact_hits_are_copies_even_beside_a_long_gap() -> None:
    ts, poses = _track(4, seed=3)
    ts[2] = ts[1] + 10_000  # a long gap between rows 1 and 2
    ts[3] = ts[2] + 20
    got = timeline.interpolate_poses(ts, poses, ts, max_gap=100)
    np.testing.assert_array_equal(got, poses)  # bit for bit: no quaternion round trip
    with pytest.raises(FormatError, match=r"gap 10000 at query index 1"):
        timeline.interpolate_poses(ts, poses, [ts[0], ts[1] + 5], max_gap=100)
    # a gap equal to the bound is allowed
    timeline.interpolate_poses(ts, poses, [ts[1] + 5], max_gap=10_000)


def test_the_track_ends_are_inside_and_anything_beyond_is_an_error() -> None:
    ts, poses = _track(3, seed=4)
    ends = timeline.interpolate_poses(ts, poses, [ts[0], ts[-1]])
    np.testing.assert_array_equal(ends, poses[[0, -1]])
    for bad in ([ts[0] - 1], [ts[-1] + 1], [ts[0], ts[-1] + 1]):
        with pytest.raises(FormatError, match="query timestamps: expected times inside"):
            timeline.interpolate_poses(ts, poses, bad, source="x.h5")
    with pytest.raises(FormatError, match="an empty track"):
        timeline.interpolate_poses(np.zeros(0, np.int64), np.zeros((0, 4, 4)), [5])


def test_no_queries_and_a_single_row_track() -> None:
    ts, poses = _track(3, seed=5)
    empty = timeline.interpolate_poses(ts, poses, np.zeros(0, np.int64))
    assert empty.shape == (0, 4, 4)
    one = timeline.interpolate_poses(ts[:1], poses[:1], [ts[0]] * 3)
    assert one.shape == (3, 4, 4)
    np.testing.assert_array_equal(one, np.repeat(poses[:1], 3, axis=0))
