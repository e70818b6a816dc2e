"""The rules of `leader check`'s scan checks at their bounds (leader.check.scan_checks).

tests/test_check.py runs the checks on written datasets; here their decisions are fed exact
timestamps and plane fits, so each threshold is tested on both sides.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from leader.check.findings import Severity
from leader.check.inventory import CheckConfig, SequenceData
from leader.check.scan_checks import (
    _ground_findings,
    _sample,
    check_scan_content,
    check_scan_pairing,
    check_scan_sizes,
)
from leader.data.specs import load_spec
from leader.geometry.rectify import PlaneFit

SPEC = load_spec("synthetic-nclt")  # sensor_up "-z"
S = 1_000_000  # microseconds per second


def _ctx(**config) -> SimpleNamespace:
    return SimpleNamespace(spec=SPEC, root=Path("."), config=CheckConfig(progress=False, **config))


def _seq(scans_us, poses_us) -> SimpleNamespace:
    gt = SimpleNamespace(timestamps_n=np.asarray(poses_us, dtype=np.int64))
    return SimpleNamespace(name="s", scan_dir=Path("s"), ground_truth=gt,
                           scan_ts_n=np.asarray(scans_us, dtype=np.int64))


def _by_severity(findings) -> dict[Severity, list]:
    out: dict[Severity, list] = {s: [] for s in Severity}
    for f in findings:
        out[f.severity].append(f)
    return out


def test_sample_takes_all_scans_or_an_even_spread_with_both_ends():
    np.testing.assert_array_equal(_sample(5, False, 5), np.arange(5))  # n == size: all
    np.testing.assert_array_equal(_sample(9, True, 3), np.arange(9))  # deep: all
    np.testing.assert_array_equal(_sample(9, False, 3), [0, 4, 8])
    picked = _sample(100, False, 7)
    assert len(picked) == 7 and picked[0] == 0 and picked[-1] == 99


def test_pairing_reports_the_largest_gap_in_seconds():
    scans = [0, 1 * S, 2 * S + 300_000, 3 * S]  # the third scan is 0.3 s from its pose
    found = check_scan_pairing(_ctx(), _seq(scans, [0, S, 2 * S, 3 * S]))
    info = _by_severity(found)[Severity.INFO][0]
    assert info.values == {"scans": 4, "unposed_scans": 1, "max_scan_pose_gap_s": 0.3}
    assert not _by_severity(found)[Severity.WARNING]


def test_pairing_gap_uses_the_nearer_neighbour_at_both_ends():
    # the first scan sits before the first pose's neighbour interval, the last after the last
    found = check_scan_pairing(_ctx(), _seq([100_000, 5 * S - 100_000], [0, S, 4 * S, 5 * S]))
    assert _by_severity(found)[Severity.INFO][0].values["max_scan_pose_gap_s"] == \
        pytest.approx(0.1)
    # a single pose: every scan is measured against it
    one = check_scan_pairing(_ctx(), _seq([2 * S], [2 * S]))
    assert _by_severity(one)[Severity.INFO][0].values["max_scan_pose_gap_s"] == 0.0


def test_pairing_warns_of_holes_strictly_past_the_bound():
    poses = [0, 4 * S]
    at_bound = check_scan_pairing(_ctx(max_pose_gap_s=2.0), _seq([2 * S], poses))
    assert not _by_severity(at_bound)[Severity.WARNING]  # 2.0 s is not more than 2.0 s
    past = check_scan_pairing(_ctx(max_pose_gap_s=1.9), _seq([0, 2 * S, 4 * S], poses))
    warning = _by_severity(past)[Severity.WARNING]
    assert len(warning) == 1 and warning[0].frames == (2 * S,)  # only the far scan is listed
    # a scan exactly at the bound is not listed beside one past it
    both = check_scan_pairing(_ctx(max_pose_gap_s=2.0), _seq([2 * S, 7 * S], [0, 4 * S, 10 * S]))
    assert _by_severity(both)[Severity.WARNING][0].frames == (7 * S,)


def test_scans_on_the_pose_range_ends_are_inside_it():
    poses = [S, 2 * S, 3 * S]
    on_ends = check_scan_pairing(_ctx(), _seq([S, 3 * S], poses))
    assert not _by_severity(on_ends)[Severity.WARNING]
    outside = check_scan_pairing(_ctx(max_pose_gap_s=10.0), _seq([S - 1, 3 * S + 1], poses))
    warning = _by_severity(outside)[Severity.WARNING]
    assert len(warning) == 1 and warning[0].frames == (S - 1, 3 * S + 1)
    # scans outside the range alone do not raise the hole warning (only inside ones count)
    far_outside = check_scan_pairing(_ctx(max_pose_gap_s=0.5), _seq([10 * S], poses))
    assert [f.message for f in _by_severity(far_outside)[Severity.WARNING]] == \
        ["1 scans lie outside the pose time range"]


def test_pairing_skips_copies_without_poses_or_without_scans():
    assert check_scan_pairing(_ctx(), _seq([0, S], [])) == []
    assert check_scan_pairing(_ctx(ground_truth_only=True), _seq([0, S], [0, S])) == []
    no_gt = _seq([0], [0])
    no_gt.ground_truth = None
    assert check_scan_pairing(_ctx(), no_gt) == []
    # poses but no scan files: only the missing-files error, no statistics
    only_poses = check_scan_pairing(_ctx(), _seq([], [0, S]))
    assert [(f.check, f.severity) for f in only_poses] == [("scan_files", Severity.ERROR)]


def _fit(ok: bool, d: float = 1.8, tilt_deg: float = 0.0) -> PlaneFit:
    t = np.deg2rad(tilt_deg)
    return PlaneFit(np.array([np.sin(t), 0.0, np.cos(t)]), d, 500, 400, ok,
                    "" if ok else "too few ground points")


def test_ground_height_warning_strictly_past_the_offset():
    prior = SPEC.rectification.sensor_height_m
    seq = _seq([0], [0])
    for offset, warned in ((0.5, False), (0.5001, True), (-0.5001, True)):
        found = _ground_findings(_ctx(max_height_offset_m=0.5), seq,
                                 [_fit(True, prior + offset)] * 3, 0)
        assert bool(_by_severity(found)[Severity.WARNING]) == warned, offset
    info = _by_severity(_ground_findings(_ctx(), seq, [_fit(True, 1.7, 2.0), _fit(True, 1.9, 4.0),
                                                      _fit(False)], 0))[Severity.INFO][0]
    assert info.values == pytest.approx({"ground_found_fraction": 2 / 3, "sensor_height_m": 1.8,
                                         "tilt_deg": 3.0})


def test_the_up_axis_error_needs_more_than_half_of_the_scans():
    seq = _seq([0], [0])
    fits = [_fit(False)] * 4
    half = _ground_findings(_ctx(), seq, fits, flipped=2)
    assert not _by_severity(half)[Severity.ERROR]  # 2 of 4 is not most
    most = _by_severity(_ground_findings(_ctx(), seq, fits, flipped=3))[Severity.ERROR]
    assert len(most) == 1 and "stored z up" in most[0].message  # the spec says z down


def test_the_no_ground_warning_needs_fewer_than_half_found():
    seq = _seq([0], [0])
    half = _ground_findings(_ctx(), seq, [_fit(True), _fit(False)], 0)
    assert not _by_severity(half)[Severity.WARNING]  # found on 1 of 2: not fewer than half
    fewer = _by_severity(_ground_findings(_ctx(), seq, [_fit(True), _fit(False), _fit(False)],
                                          0))[Severity.WARNING]
    assert len(fewer) == 1 and "no ground plane on 2 of 3" in fewer[0].message
    assert "too few ground points" in fewer[0].message
    assert _ground_findings(_ctx(), seq, [], 0) == []


def _sized(sizes_bytes) -> SequenceData:
    n = len(sizes_bytes)
    return SequenceData("s", "train", Path("."), scan_dir=Path("s"),
                        scan_ts_n=np.arange(n, dtype=np.int64) * S,
                        scan_paths=[Path(f"s/{k}.bin") for k in range(n)],
                        scan_sizes_n=np.asarray(sizes_bytes, dtype=np.int64),
                        empty_n=np.zeros(n, bool), truncated_n=np.zeros(n, bool))


def test_points_per_scan_come_from_the_sizes_and_warn_below_the_minimum():
    # NCLT sync records are 8 bytes: 1,000 / 999 / 3,000 points
    found = check_scan_sizes(_ctx(min_points=1000), _sized([8000, 7992, 24000]))
    info = _by_severity(found)[Severity.INFO][0]
    assert info.values == {"points_median": 1000.0, "points_min": 999.0}
    warning = _by_severity(found)[Severity.WARNING]
    assert len(warning) == 1 and warning[0].frames == (S,)  # 1,000 points are enough


def test_range_statistics_are_medians_over_the_parsed_scans():
    radii = {0: 2.0, 1: 4.0, 2: 30.0}  # every point of scan k lies at radius r_k ... r_k + 10

    def read_scan(path):
        r = radii[int(path.stem)] + np.linspace(0.0, 10.0, 101)
        return SimpleNamespace(points=np.column_stack([r, np.zeros_like(r), np.zeros_like(r)]))

    spec = SimpleNamespace(read_scan=read_scan)
    ctx = SimpleNamespace(spec=spec, root=Path("."), config=CheckConfig(progress=False))
    found = check_scan_content(ctx, _sized([8] * 3))
    info = _by_severity(found)[Severity.INFO][0]
    # per scan (min, median, p99, max) = (r, r + 5, r + 9.9, r + 10); medians over scans: r = 4
    assert info.values == pytest.approx({"range_median_m": 9.0, "range_p99_m": 13.9})
    assert "median min 4.00 m, median 9.00 m, p99 13.9 m, max 14.0 m" in info.message
