"""NCLT formats: velodyne_sync, velodyne_hits, groundtruth CSV, pairing; checked against
independent parsers written here (byte arithmetic, struct, the csv module)."""

from __future__ import annotations

import csv
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from leader.data.formats import base, nclt, timeline
from leader.errors import FormatError
from leader.geometry import se3


def independent_sync_parse(data: bytes, signed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """x, y, z metres and (intensity, laser id) from raw bytes, by byte arithmetic."""
    b = np.frombuffer(data, dtype=np.uint8).reshape(-1, 8).astype(np.int64)
    coords = b[:, 0:6:2] + 256 * b[:, 1:6:2]
    if signed:
        coords = np.where(coords >= 32768, coords - 65536, coords)
    return coords * 0.005 - 100.0, b[:, 6:8]


coords_m = hnp.arrays(
    np.float64, st.tuples(st.integers(0, 40), st.just(3)),
    elements=st.floats(-100.0, 227.675, allow_nan=False),
)


@given(coords_m)
def test_sync_round_trip_within_quantisation(tmp_path_factory, pts):
    path = tmp_path_factory.mktemp("sync") / "1.bin"
    n = len(pts)
    inten, lid = np.arange(n) % 256, (np.arange(n) * 7) % 32
    nclt.write_velodyne_sync(path, pts, inten, lid)
    xyz, extra = independent_sync_parse(path.read_bytes())
    assert np.abs(xyz - pts).max(initial=0.0) <= 0.0025 + 1e-9
    scan = nclt.read_velodyne_sync(path)
    assert scan.points.dtype == np.float64 and scan.intensity.dtype == np.uint8
    np.testing.assert_array_equal(scan.points, xyz)
    np.testing.assert_array_equal(scan.intensity, inten)
    np.testing.assert_array_equal(scan.laser_id, lid)
    np.testing.assert_array_equal(extra, np.stack([inten, lid], axis=1))


def test_point_at_plus_70_m_is_read_unsigned(tmp_path):
    path = tmp_path / "1.bin"
    nclt.write_velodyne_sync(path, [[70.0, -50.0, 227.675]])
    scan = nclt.read_velodyne_sync(path)
    np.testing.assert_allclose(scan.points[0], [70.0, -50.0, 227.675], atol=1e-9)
    signed, _ = independent_sync_parse(path.read_bytes(), signed=True)
    assert signed[0, 0] == pytest.approx(-257.68)  # what a signed-int16 loader would return
    assert abs(signed[0, 0] - scan.points[0, 0]) > 300


def test_reader_on_hand_packed_records(tmp_path):
    raw = [(0, 20000, 65535, 7, 31), (34000, 12768, 12769, 255, 0)]
    path = tmp_path / "2.bin"
    path.write_bytes(b"".join(struct.pack("<HHHBB", *r) for r in raw))
    scan = nclt.read_velodyne_sync(path)
    expected = np.array([r[:3] for r in raw]) * 0.005 - 100.0
    np.testing.assert_array_equal(scan.points, expected)
    assert scan.points[1, 0] == pytest.approx(70.0)
    assert scan.intensity.tolist() == [7, 255] and scan.laser_id.tolist() == [31, 0]


def test_sync_writer_rounds_to_nearest_and_packs_like_struct(tmp_path):
    path = tmp_path / "3.bin"
    nclt.write_velodyne_sync(path, [[0.0024, 0.0026, -100.0]], [9], [3])
    assert path.read_bytes() == struct.pack("<HHHBB", 20000, 20001, 0, 9, 3)


def test_truncated_sync_file_names_file_and_size(tmp_path):
    path = tmp_path / "4.bin"
    path.write_bytes(b"\x00" * 13)
    with pytest.raises(FormatError, match=r"4\.bin: file size: expected a multiple of 8"):
        nclt.read_velodyne_sync(path)


def test_out_of_range_points_rejected_or_clipped(tmp_path):
    path = tmp_path / "5.bin"
    with pytest.raises(FormatError, match=r"5\.bin: points: expected coordinates in"):
        nclt.write_velodyne_sync(path, [[228.0, 0.0, 0.0]])
    assert not path.exists()
    with pytest.raises(FormatError, match="points"):
        nclt.write_velodyne_sync(path, [[np.nan, 0.0, 0.0]])
    nclt.write_velodyne_sync(path, [[228.0, -101.0, 0.0]], clip=True)
    np.testing.assert_allclose(nclt.read_velodyne_sync(path).points[0, :2], [227.675, -100.0])
    with pytest.raises(FormatError, match="intensity"):
        nclt.write_velodyne_sync(path, [[0.0, 0.0, 0.0]], intensity=[300])


def test_hits_round_trip_against_struct_header(tmp_path):
    rng = np.random.default_rng(1)
    packets = []
    for k, n in enumerate([3, 0, 5]):
        pts = np.round(rng.uniform(-50, 150, (n, 3)) / 0.005) * 0.005
        inten, lid = rng.integers(0, 256, n), rng.integers(0, 32, n)
        scan = base.Scan(pts, inten.astype(np.uint8), lid.astype(np.uint8))
        packets.append(nclt.HitsPacket(1_326_030_975_000_000 + k, scan))
    path = tmp_path / "velodyne_hits.bin"
    assert nclt.write_velodyne_hits(path, packets) == 3
    data = path.read_bytes()
    offset = 0
    for packet in packets:  # independent header parse by byte offsets
        assert struct.unpack_from("<4H", data, offset) == (44444,) * 4
        (n_hits,) = struct.unpack_from("<I", data, offset + 8)
        (utime,) = struct.unpack_from("<Q", data, offset + 12)
        assert data[offset + 20 : offset + 24] == b"\x00" * 4
        assert (n_hits, utime) == (len(packet.scan.points), packet.utime)
        xyz, _ = independent_sync_parse(data[offset + 24 : offset + 24 + 8 * n_hits])
        np.testing.assert_allclose(xyz.reshape(-1, 3), packet.scan.points, atol=1e-9)
        offset += 24 + 8 * n_hits
    assert offset == len(data)
    read = list(nclt.iter_velodyne_hits(path))
    assert [p.utime for p in read] == [p.utime for p in packets]
    for got, want in zip(read, packets, strict=True):
        np.testing.assert_allclose(got.scan.points, want.scan.points, atol=1e-9)
        np.testing.assert_array_equal(got.scan.laser_id, want.scan.laser_id)


def test_hits_bad_magic_and_truncation(tmp_path):
    path = tmp_path / "velodyne_hits.bin"
    path.write_bytes(struct.pack("<4HIQ4x", 44444, 44444, 1, 44444, 0, 5))
    with pytest.raises(FormatError, match=r"velodyne_hits\.bin: packet magic at byte 0"):
        list(nclt.iter_velodyne_hits(path))
    path.write_bytes(struct.pack("<4HIQ4x", *(44444,) * 4, 2, 5) + b"\x00" * 9)
    with pytest.raises(FormatError, match="hits of the packet at byte 0: expected 2 records"):
        list(nclt.iter_velodyne_hits(path))
    # The offset of a later packet counts every byte before it: a 24-byte header with 2 hits
    # of 8 bytes, then a second header at byte 40 with a bad magic.
    first = struct.pack("<4HIQ4x", *(44444,) * 4, 2, 5) + b"\x00" * 16
    path.write_bytes(first + struct.pack("<4HIQ4x", 44444, 1, 44444, 44444, 0, 6))
    with pytest.raises(FormatError, match=r"packet magic at byte 40"):
        list(nclt.iter_velodyne_hits(path))


def test_encoder_checks_the_shape_and_rejects_out_of_range_by_default():
    with pytest.raises(FormatError, match=r"points: expected \(N, 3\) metres"):
        nclt.encode_records(np.zeros((2, 4)))
    with pytest.raises(FormatError, match=r"points: expected \(N, 3\) metres"):
        nclt.encode_records(np.zeros(3))
    with pytest.raises(FormatError, match="pass clip=True to clip"):
        nclt.encode_records([[228.0, 0.0, 0.0]])  # clipping is opt-in


def random_track(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    poses = []
    for _ in range(n):
        roll, pitch, yaw = rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)
        poses.append(se3.pose_from_xyzrpy(*rng.normal(0, 300, 3), roll, pitch, yaw))
    return 1_326_030_975_726_043 + 10_000 * np.arange(n), np.stack(poses)


def test_groundtruth_csv_round_trip_and_independent_parse(tmp_path):
    utimes, poses = random_track(np.random.default_rng(2), 40)
    path = tmp_path / "groundtruth_2012-01-22.csv"
    nclt.write_groundtruth_csv(path, utimes, poses)
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert all(len(r) == 7 for r in rows) and len(rows) == 40
    for row, u, T in zip(rows, utimes, poses, strict=True):
        assert int(row[0]) == u
        R = se3.euler_to_matrix(float(row[4]), float(row[5]), float(row[6]))
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)
        np.testing.assert_array_equal([float(v) for v in row[1:4]], T[:3, 3])
    gt = nclt.read_groundtruth_csv(path)
    assert gt.utimes.dtype == np.int64 and gt.n_nan_rows == 0
    np.testing.assert_array_equal(gt.utimes, utimes)
    assert np.abs(gt.poses - poses).max() < 1e-12
    assert base.rotation_errors(gt.poses[:, :3, :3]).max() < 1e-9


def test_groundtruth_csv_drops_nan_rows(tmp_path):
    path = tmp_path / "gt.csv"
    path.write_text("100,1.0,2.0,3.0,0.0,0.0,0.5\n200,nan,nan,nan,nan,nan,nan\n"
                    "300,1.5,2.0,3.0,0.1,0.0,0.5\n400,2.0,NaN,3.0,0.0,0.0,0.5")
    gt = nclt.read_groundtruth_csv(path)
    assert gt.n_nan_rows == 2 and gt.utimes.tolist() == [100, 300]
    np.testing.assert_allclose(gt.poses[1], se3.pose_from_xyzrpy(1.5, 2.0, 3.0, 0.1, 0.0, 0.5))
    with pytest.raises(FormatError, match=r"gt\.csv: line 2: expected finite pose values"):
        nclt.read_groundtruth_csv(path, drop_nan=False)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("100,1,2,3,0,0,0\n200,1,2,3,0,0\n", r"line 2: expected 7 comma-separated fields"),
        ("100,1,2,3,0,0,0\n200,1,2,x,0,0,0\n", r"line 2 column 'z': expected a number"),
        ("100,1,2,3,0,0,0,9\n", r"line 1: expected 7 comma-separated fields"),
        ("100.5,1,2,3,0,0,0\n", r"column 'utime': expected integer timestamps"),
        ("200,1,2,3,0,0,0\n100,1,2,3,0,0,0\n", r"column 'utime': expected strictly increasing"),
    ],
)
def test_malformed_groundtruth_rows(tmp_path, text, message):
    path = tmp_path / "groundtruth_bad.csv"
    path.write_text(text)
    with pytest.raises(FormatError, match=r"groundtruth_bad\.csv: " + message):
        nclt.read_groundtruth_csv(path)


def test_nearest_and_interpolated_pairing():
    # yaw and x grow linearly: the exact pose at any time is known in closed form
    gt_ts = np.arange(0, 1_000_000, 10_000)
    pose_at = lambda t: se3.pose_from_xyzrpy(t * 1e-5, 0.0, 0.0, 0.0, 0.0, t * 1e-6)  # noqa: E731
    gt = np.stack([pose_at(t) for t in gt_ts])
    scans = np.array([5_000, 123_456, 990_000, 3_000, 7_000])
    near = nclt.scan_poses(gt_ts, gt, scans)
    # 5_000 is a tie between rows 0 and 1: the earlier row wins
    np.testing.assert_allclose(near[:, 0, 3], [0.0, 1.2, 9.9, 0.0, 0.1], atol=1e-12)
    interp = nclt.scan_poses(gt_ts, gt, scans, method="interpolate")
    for T, t in zip(interp, scans, strict=True):
        assert se3.pose_error(T, pose_at(t))[0] < 1e-12
        assert se3.pose_error(T, pose_at(t))[1] < 1e-9
    with pytest.raises(FormatError, match="query timestamps"):
        nclt.scan_poses(gt_ts, gt, [2_000_000], method="interpolate")
    with pytest.raises(FormatError, match="within 1000"):
        nclt.scan_poses(gt_ts, gt, [5_000], max_dt_us=1_000)
    holes = np.delete(np.arange(len(gt_ts)), [12, 13])  # a hole left by dropped NaN rows
    with pytest.raises(FormatError, match="gap 30000"):
        nclt.scan_poses(gt_ts[holes], gt[holes], [125_000], method="interpolate", max_dt_us=20_000)
    assert timeline.nearest_indices([10], [0, 99]).tolist() == [0, 0]


def test_paths_and_listing(tmp_path):
    assert nclt.sync_scan_path(tmp_path, "2012-01-22", 42) == (
        tmp_path / "2012-01-22" / "velodyne_sync" / "42.bin")
    assert nclt.groundtruth_csv_path(tmp_path, "2012-01-22").name == "groundtruth_2012-01-22.csv"
    assert nclt.hits_path(tmp_path, "d") == tmp_path / "d" / "velodyne_hits.bin"
    for utime in (30, 4, 1000):
        nclt.write_velodyne_sync(nclt.sync_scan_path(tmp_path, "d", utime), [[0.0, 0.0, 0.0]])
    (nclt.sync_dir(tmp_path, "d") / ".7.bin.tmp").write_bytes(b"")  # a stray temporary file
    utimes, paths = nclt.list_sync_scans(tmp_path, "d")
    assert utimes.tolist() == [4, 30, 1000] and [p.name for p in paths] == ["4.bin", "30.bin",
                                                                            "1000.bin"]
    with pytest.raises(FormatError, match="velodyne_sync directory not found"):
        nclt.list_sync_scans(tmp_path, "missing")


def test_body_to_velodyne_constant_matches_published_degrees():
    x, y, z, roll, pitch, yaw = se3.xyzrpy_from_pose(nclt.body_to_velodyne())
    np.testing.assert_allclose([x, y, z], [0.002, -0.004, -0.957], atol=1e-12)
    np.testing.assert_allclose(np.rad2deg([roll, pitch, yaw]), [0.807, 0.166, -90.703], atol=1e-9)


def test_batched_euler_matches_se3():
    rng = np.random.default_rng(3)
    angles = rng.uniform(-np.pi, np.pi, (20, 3))
    batch = base.euler_to_matrix_batch(angles[:, 0], angles[:, 1], angles[:, 2])
    for R, (r, p, y) in zip(batch, angles, strict=True):
        np.testing.assert_allclose(R, se3.euler_to_matrix(r, p, y), atol=1e-15)


def test_batched_pose_to_euler_matches_se3_including_gimbal_lock():
    rng = np.random.default_rng(10)
    poses = [se3.random_pose(rng) for _ in range(20)]
    poses += [se3.pose_from_xyzrpy(1, 2, 3, 0.3, np.pi / 2, 0.5),
              se3.pose_from_xyzrpy(1, 2, 3, 0.3, -np.pi / 2, 0.5)]
    batch = base.xyzrpy_from_poses(np.stack(poses))
    for row, T in zip(batch, poses, strict=True):
        np.testing.assert_allclose(row, se3.xyzrpy_from_pose(T), atol=1e-12)
        np.testing.assert_allclose(se3.pose_from_xyzrpy(*row), T, atol=1e-12)


def test_range_limits_are_exact_and_errors_name_the_bad_point(tmp_path):
    """Raw 65535 (227.675 m) and 0 (-100 m) are valid, raw 65536 (227.68 m) is not (it would
    wrap to 0 in uint16); the message names the first bad point, not a valid edge point."""
    path = tmp_path / "6.bin"
    nclt.write_velodyne_sync(path, [[227.675, -100.0, 0.0]])
    np.testing.assert_allclose(nclt.read_velodyne_sync(path).points[0], [227.675, -100.0, 0.0],
                               atol=1e-9)
    with pytest.raises(FormatError, match=r"coordinates in \[-100.0, 227.675\] m"):
        nclt.write_velodyne_sync(path, [[227.68, 0.0, 0.0]])
    with pytest.raises(FormatError, match=r"point \[228.0, 0.0, 0.0\]"):
        nclt.write_velodyne_sync(path, [[-100.0, 0.0, 0.0], [227.675, 0, 0], [228.0, 0.0, 0.0]])
    with pytest.raises(FormatError, match="finite values"):
        nclt.write_velodyne_sync(path, [[np.inf, 0.0, 0.0]])


def test_hits_writer_rejects_out_of_range_points_by_default(tmp_path):
    scan = base.Scan(np.array([[300.0, 0.0, 0.0]]), np.zeros(1, np.uint8), np.zeros(1, np.uint8))
    with pytest.raises(FormatError, match="clip=True"):
        nclt.write_velodyne_hits(tmp_path / "h.bin", [nclt.HitsPacket(1, scan)])
    nclt.write_velodyne_hits(tmp_path / "h.bin", [nclt.HitsPacket(1, scan)], clip=True)
    (packet,) = nclt.iter_velodyne_hits(tmp_path / "h.bin")
    assert packet.scan.points[0, 0] == pytest.approx(227.675)


def test_groundtruth_nan_in_any_pose_column_is_dropped(tmp_path):
    path = tmp_path / "gt.csv"
    rows = ["100,1,2,3,0,0,0"] + [",".join("nan" if c == k else "1" for c in range(1, 7))
                                  .join([f"{200 + k},", ""]) for k in range(1, 7)]
    path.write_text("\n".join(rows))
    gt = nclt.read_groundtruth_csv(path)
    assert gt.n_nan_rows == 6 and gt.utimes.tolist() == [100]
