"""Oxford formats: planar .bin, raw .png, timestamps, INS, extrinsics, sensor poses; checked
against independent parsers written here (struct, a hand-written PNG chunk decoder, csv)."""

from __future__ import annotations

import csv
import io
import re
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image

from leader.data.formats import base, hdl32e, oxford
from leader.errors import FormatError
from leader.geometry import se3

# --- .bin ----------------------------------------------------------------------------------------


def test_bin_round_trip_exact_float32_planar(tmp_path):
    rng = np.random.default_rng(4)
    pts = rng.normal(0, 40, (257, 3)).astype(np.float32)
    refl = rng.uniform(0, 255, 257).astype(np.float32)
    path = tmp_path / "1547215350181028.bin"
    oxford.write_velodyne_bin(path, pts, refl)
    data = path.read_bytes()
    values = np.array(struct.unpack(f"<{4 * 257}f", data))  # planar: x.., y.., z.., r..
    np.testing.assert_array_equal(values[:257], pts[:, 0])
    np.testing.assert_array_equal(values[3 * 257 :], refl)
    scan = oxford.read_velodyne_bin(path)
    assert scan.points.dtype == np.float64 and scan.laser_id is None
    np.testing.assert_array_equal(scan.points, pts.astype(np.float64))
    np.testing.assert_array_equal(scan.intensity, refl)
    wrong_nx4 = values.reshape(-1, 4)[:, :3]  # the misreading of one public loader
    assert np.abs(wrong_nx4 - pts).max() > 1.0


def test_bin_truncated(tmp_path):
    path = tmp_path / "1.bin"
    path.write_bytes(b"\x00" * 20)
    with pytest.raises(FormatError, match=r"1\.bin: file size: expected a multiple of 16"):
        oxford.read_velodyne_bin(path)


# --- .png ----------------------------------------------------------------------------------------


def independent_png_decode(data: bytes) -> np.ndarray:
    """Decode an 8-bit grayscale, filter-0 PNG by walking its chunks."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, size = 8, b"", None
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, payload = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(kind + payload)
        if kind == b"IHDR":
            width, height, depth, color = struct.unpack(">IIBB", payload[:10])
            assert (depth, color) == (8, 0)
            size = (height, width)
        elif kind == b"IDAT":
            idat += payload
        pos += 12 + length
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(size[0], size[1] + 1)
    assert np.all(raw[:, 0] == 0)
    return raw[:, 1:]


def independent_fields(img: np.ndarray) -> tuple[np.ndarray, ...]:
    """ranges (m), azimuth units, timestamps from a raw image, by byte arithmetic."""
    im = img.astype(np.int64)
    ranges = (im[32:96:2] + 256 * im[33:96:2]) * 0.002
    az = im[96] + 256 * im[97]
    ts = sum(im[98 + k] << (8 * k) for k in range(8))
    return ranges, az, ts


@st.composite
def raw_scans(draw):
    cols = draw(st.integers(1, 30))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    range_units = rng.integers(0, 65536, (32, cols))
    az_units = rng.integers(0, 36000, cols)
    return (range_units, rng.integers(0, 256, (32, cols)).astype(np.uint8), az_units,
            1_547_215_350_181_028 + np.sort(rng.integers(0, 10**6, cols)))


@given(raw_scans())
def test_png_round_trip_exact(tmp_path_factory, scan):
    range_units, inten, az_units, ts = scan
    path = tmp_path_factory.mktemp("png") / "1.png"
    ranges, az = range_units * 0.002, az_units * (2 * np.pi / 36000)
    oxford.write_velodyne_png(path, ranges, inten, az, ts)
    img = independent_png_decode(path.read_bytes())
    assert img.shape == (106, len(ts))
    r_ind, az_ind, ts_ind = independent_fields(img)
    np.testing.assert_array_equal(img[:32], inten)
    np.testing.assert_array_equal(r_ind, ranges)
    np.testing.assert_array_equal(az_ind, az_units)
    np.testing.assert_array_equal(ts_ind, ts)
    raw = oxford.read_velodyne_png(path)
    np.testing.assert_array_equal(raw.ranges, ranges)
    np.testing.assert_array_equal(raw.intensities, inten)
    np.testing.assert_allclose(raw.azimuths, az, rtol=0, atol=1e-15)
    assert raw.timestamps.dtype == np.int64
    np.testing.assert_array_equal(raw.timestamps, ts)


def test_png_reader_accepts_other_encoders(tmp_path):
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (106, 64)).astype(np.uint8)
    path = tmp_path / "pil.png"
    Image.fromarray(img).save(path, optimize=True)  # adaptive filters, other zlib level
    raw = oxford.read_velodyne_png(path)
    r_ind, az_ind, ts_ind = independent_fields(img)
    np.testing.assert_array_equal(raw.ranges, r_ind)
    np.testing.assert_allclose(raw.azimuths, az_ind * 2 * np.pi / 36000, atol=1e-15)
    np.testing.assert_array_equal(raw.timestamps, ts_ind)


def test_png_encoding_rounds_to_resolution():
    img = oxford.encode_velodyne_png(np.full((32, 2), 10.0009), np.zeros((32, 2)),
                                     [np.deg2rad(359.996), np.deg2rad(0.004)], [1, 2])
    r, az, _ = independent_fields(img)
    np.testing.assert_allclose(r, 10.0, atol=1e-12)
    assert az.tolist() == [0, 0]  # 359.996 deg rounds to 360.00 = 0


def test_png_bad_inputs(tmp_path):
    rgb = tmp_path / "rgb.png"
    Image.new("RGB", (4, 106)).save(rgb)
    with pytest.raises(FormatError, match=r"rgb\.png: image mode: expected 8-bit grayscale"):
        oxford.read_velodyne_png(rgb)
    short = tmp_path / "short.png"
    Image.new("L", (4, 100)).save(short)
    with pytest.raises(FormatError, match=r"short\.png: image: expected \(106, C\)"):
        oxford.read_velodyne_png(short)
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(FormatError, match="signature"):
        oxford.read_velodyne_png(tmp_path / "junk.png")
    with pytest.raises(FormatError, match="ranges: expected values in"):
        oxford.write_velodyne_png(tmp_path / "x.png", np.full((32, 1), 140.0),
                                  np.zeros((32, 1)), [0.0], [0])
    assert not (tmp_path / "x.png").exists()


def test_png_to_points_geometry_and_row_order():
    cols = 8
    az = np.arange(cols) * (2 * np.pi / cols)
    ranges = np.full((32, cols), 20.0)
    ranges[5, 3] = 0.9  # below the 1 m minimum: dropped
    scan = oxford.png_to_points(ranges, np.arange(32 * cols).reshape(32, cols) % 256, az)
    assert len(scan.points) == 32 * cols - 1
    # independent model: row i holds the laser with the (i+1)-th highest true elevation; the
    # Oxford sensor frame is z-down, so the SDK's angle is minus the true elevation
    true_elev = np.deg2rad(np.sort([(-92 + 4 * k) / 3 for k in range(32)])[::-1])
    e = -true_elev[:, None]
    x = np.sin(az) * 20 * np.cos(e)
    y = -np.cos(az) * 20 * np.cos(e)
    z = 20 * np.sin(e) - 0.090805 + 0 * az
    keep = np.ones((32, cols), bool)
    keep[5, 3] = False
    np.testing.assert_allclose(scan.points, np.stack([x[keep], y[keep], z[keep]], 1), atol=1e-12)
    assert scan.points[0, 2] < 0 < scan.points[-1, 2]  # top laser first: above (z down)
    np.testing.assert_allclose(hdl32e.ELEVATIONS_DEG_BY_LASER_ID[scan.laser_id],
                               np.rad2deg(np.repeat(true_elev, cols)[keep.ravel()]), atol=1e-9)
    np.testing.assert_allclose(np.rad2deg(oxford.PNG_ROW_ANGLES_RAD[[0, -1]]), [-32 / 3, 92 / 3])


def test_laser_id_table_matches_published_firing_order():
    published = [-30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33, -25.33, -4.00,
                 -24.00, -2.67, -22.67, -1.33, -21.33, 0.00, -20.00, 1.33, -18.67, 2.67, -17.33,
                 4.00, -16.00, 5.33, -14.67, 6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67]
    np.testing.assert_allclose(hdl32e.ELEVATIONS_DEG_BY_LASER_ID, published, atol=0.005)


# --- timestamps, INS, extrinsics -----------------------------------------------------------------


def test_timestamps_round_trip_and_errors(tmp_path):
    path = tmp_path / "velodyne_left.timestamps"
    ts = np.array([1547215350181028, 1547215350207902, 1547215350257622])
    oxford.write_timestamps(path, ts)
    assert path.read_text().splitlines() == [f"{t} 1" for t in ts]
    got, chunks = oxford.read_timestamps(path)
    assert got.dtype == np.int64 and got.tolist() == ts.tolist() and chunks.tolist() == [1, 1, 1]
    path.write_text("5 1\n4 1")
    with pytest.raises(FormatError, match=r"timestamps: expected strictly increasing"):
        oxford.read_timestamps(path)
    path.write_text("5 1 3\n")
    with pytest.raises(FormatError, match=r"columns: expected 2"):
        oxford.read_timestamps(path)


def utm_track(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    poses = np.stack([se3.pose_from_xyzrpy(5_735_700.123456789 + rng.normal(0, 300),
                                           620_014.987654321 + rng.normal(0, 300),
                                           -110.5 + rng.normal(), *rng.uniform(-0.2, 0.2, 2),
                                           rng.uniform(-3, 3)) for _ in range(n)])
    return 1_547_215_350_000_000 + 20_000 * np.arange(n), poses


def test_ins_csv_round_trip_float64_at_utm(tmp_path):
    ts, poses = utm_track(30, np.random.default_rng(6))
    path = tmp_path / "gps" / "ins.csv"
    oxford.write_ins_csv(path, ts, poses, extra={"altitude": np.full(30, 123.5)})
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == list(oxford.INS_COLUMNS)
    northing = np.array([float(r["northing"]) for r in rows])
    np.testing.assert_array_equal(northing, poses[:, 0, 3])  # exact: never through float32
    assert {r["ins_status"] for r in rows} == {"INS_SOLUTION_GOOD"}
    assert float(rows[3]["altitude"]) == 123.5
    ins = oxford.read_ins_csv(path)
    np.testing.assert_array_equal(ins.timestamps, ts)
    assert np.abs(ins.poses - poses).max() < 1e-9  # 1e-12 relative at 5.7e6 m
    np.testing.assert_array_equal(ins.poses[:, :3, 3], poses[:, :3, 3])
    assert base.rotation_errors(ins.poses[:, :3, :3]).max() < 1e-9


def test_ins_csv_errors(tmp_path):
    path = tmp_path / "ins.csv"
    path.write_text("timestamp,northing\n1,2\n")
    with pytest.raises(FormatError, match=r"ins\.csv: header: expected timestamp,ins_status"):
        oxford.read_ins_csv(path)
    good = ",".join(oxford.INS_COLUMNS) + "\n"
    row = "1,OK,0,0,0,5735000.5,620000.25,-110,30U,0,0,0,0.1,0.2,{yaw}\n"
    path.write_text(good + row.format(yaw=0.3) + row.format(yaw="abc").replace("1,", "2,", 1))
    with pytest.raises(FormatError, match=r"line 3 column 'yaw': expected a number"):
        oxford.read_ins_csv(path)
    path.write_text(good + row.format(yaw=0.3))
    ins = oxford.read_ins_csv(path)
    assert ins.status == ("OK",)
    np.testing.assert_array_equal(ins.poses[0, :3, 3], [5735000.5, 620000.25, -110.0])


def test_extrinsics_files_and_constants(tmp_path):
    path = tmp_path / "velodyne_left.txt"
    path.write_text("-0.60072 -0.34077 -0.26837 -0.0053948 -0.041998 -3.1337\n")
    np.testing.assert_allclose(oxford.read_extrinsics(path), oxford.extrinsic_pose("velodyne_left"),
                               atol=1e-15)
    oxford.write_extrinsics(tmp_path / "ins.txt", oxford.EXTRINSICS_XYZRPY["ins"])
    assert [float(v) for v in (tmp_path / "ins.txt").read_text().split()] == [
        -1.7132, 0.1181, 1.1948, -0.0125, 0.0400, 0.0050]
    path.write_text("1 2 3\n")
    with pytest.raises(FormatError, match=r"velodyne_left\.txt: contents: expected one line"):
        oxford.read_extrinsics(path)
    with pytest.raises(FormatError, match="extrinsic"):
        oxford.extrinsic_pose("radar")


def test_sensor_pose_composition_and_proper_interpolation():
    T_ins, T_lidar = oxford.extrinsic_pose("ins"), oxford.extrinsic_pose("velodyne_left")
    rng = np.random.default_rng(7)
    T_world_ins = utm_track(1, rng)[1][0]
    got = oxford.sensor_poses_from_ins(T_world_ins[None])[0]
    # independently: vehicle pose first, then the sensor's mounting on the vehicle
    T_world_vehicle = T_world_ins @ np.linalg.inv(T_ins)
    origin = T_world_vehicle[:3, :3] @ T_lidar[:3, 3] + T_world_vehicle[:3, 3]
    np.testing.assert_allclose(got[:3, 3], origin, atol=1e-8)
    np.testing.assert_allclose(got[:3, :3], T_world_vehicle[:3, :3] @ T_lidar[:3, :3], atol=1e-12)
    # halfway between two INS rows: halfway translation and yaw, not the SDK's floored lower row
    a = se3.pose_from_xyzrpy(5_735_000.0, 620_000.0, -110.0, 0.0, 0.0, 0.0)
    b = se3.pose_from_xyzrpy(5_735_001.0, 620_000.0, -110.0, 0.0, 0.0, 0.2)
    ins = oxford.InsTrack(np.array([0, 20_000]), np.stack([a, b]), ("", ""))
    mid = oxford.sensor_poses_at(ins, [10_000], T_ins=np.eye(4), T_sensor=np.eye(4))[0]
    np.testing.assert_allclose(mid[:3, 3], [5_735_000.5, 620_000.0, -110.0], atol=1e-9)
    assert se3.matrix_to_euler(mid[:3, :3])[2] == pytest.approx(0.1, abs=1e-12)


def test_oxford_paths(tmp_path):
    seq = "2019-01-11-14-02-26"
    assert oxford.velodyne_scan_path(tmp_path, seq, 7) == (
        tmp_path / f"{seq}-radar-oxford-10k" / "velodyne_left" / "7.bin")
    assert oxford.sequence_dir(tmp_path, seq + "-radar-oxford-10k") == oxford.sequence_dir(
        tmp_path, seq)
    assert oxford.ins_path(tmp_path, seq).parts[-2:] == ("gps", "ins.csv")
    assert oxford.timestamps_path(tmp_path, seq).name == "velodyne_left.timestamps"
    for ts in (20, 3):
        oxford.write_velodyne_bin(oxford.velodyne_scan_path(tmp_path, seq, ts), [[1, 2, 3]], [4])
    assert oxford.list_velodyne_scans(tmp_path, seq)[0].tolist() == [3, 20]


def test_png_module_rejects_bad_images():
    from leader.data.formats import png

    with pytest.raises(FormatError, match="image"):
        png.encode_gray8(np.zeros((2, 2), dtype=np.uint16))
    buf = io.BytesIO()
    Image.new("L", (3, 2), color=9).save(buf, format="PNG")
    assert png.decode_gray8(buf.getvalue()).tolist() == [[9, 9, 9], [9, 9, 9]]
    with pytest.raises(FormatError, match="image data"):
        png.decode_gray8(buf.getvalue()[:40])


# --- every check on its own (mutation round five) -----------------------------------------------

PUBLISHED_EXTRINSICS = {  # the SDK's extrinsics files (x y z m, roll pitch yaw rad)
    "velodyne_left": (-0.60072, -0.34077, -0.26837, -0.0053948, -0.041998, -3.1337),
    "velodyne_right": (-0.61153, 0.55676, -0.27023, 0.0027052, -0.041999, -3.1357),
    "ins": (-1.7132, 0.1181, 1.1948, -0.0125, 0.0400, 0.0050),
}


def test_published_extrinsics_of_every_sensor():
    assert oxford.EXTRINSICS_XYZRPY == PUBLISHED_EXTRINSICS
    for name, xyzrpy in PUBLISHED_EXTRINSICS.items():
        np.testing.assert_array_equal(oxford.extrinsic_pose(name), se3.pose_from_xyzrpy(*xyzrpy))
    # The two lidars sit side by side behind the INS, both looking backwards (yaw ~ -pi).
    left, right = (oxford.extrinsic_pose(n) for n in ("velodyne_left", "velodyne_right"))
    assert left[1, 3] < 0 < right[1, 3]
    assert left[0, 0] < -0.99 and right[0, 0] < -0.99


@pytest.mark.parametrize("points, refl, what", [
    (np.zeros((3, 2)), np.zeros(3), "shapes (3, 2) and (3,)"),  # points not (N, 3)
    (np.zeros(3), np.zeros(3), "shapes (3,) and (3,)"),  # points not 2-D
    (np.zeros((3, 3)), np.zeros(2), "shapes (3, 3) and (2,)"),  # one reflectance short
])
def test_bin_writer_rejects_each_bad_shape(tmp_path, points, refl, what):
    path = tmp_path / "1.bin"
    with pytest.raises(FormatError, match=rf"1\.bin: points/reflectance: .*got {re.escape(what)}"):
        oxford.write_velodyne_bin(path, points, refl)
    assert not path.exists()


@pytest.mark.parametrize("bad", ["points", "reflectance"])
def test_bin_writer_rejects_a_nan_in_either_array(tmp_path, bad):
    pts, refl = np.ones((4, 3)), np.ones(4)
    (pts if bad == "points" else refl)[1:2] = np.nan
    with pytest.raises(FormatError, match="finite values"):
        oxford.write_velodyne_bin(tmp_path / "1.bin", pts, refl)


def test_png_range_limits_are_inclusive():
    top = 65535 * 0.002  # the largest uint16 range: 131.07 m
    assert abs(oxford.MAX_PNG_RANGE_M - 131.07) < 1e-12
    img = oxford.encode_velodyne_png(np.array([[0.0, top]] * 32), np.zeros((32, 2)),
                                     [0.0, 1.0], [1, 2])
    r, _, _ = independent_fields(img)
    np.testing.assert_allclose(r[:, 0], 0.0)  # 0 = no return, allowed
    np.testing.assert_allclose(r[:, 1], top, atol=1e-12)  # no wrap at the top
    for bad in (top + 0.001, -0.001):
        with pytest.raises(FormatError, match="ranges: expected values in"):
            oxford.encode_velodyne_png(np.full((32, 1), bad), np.zeros((32, 1)), [0.0], [0])


@pytest.mark.parametrize("ranges", [np.zeros((31, 2)), np.zeros((32, 0)), np.zeros(32),
                                    np.full((32, 2), np.nan)])
def test_png_encoder_rejects_each_bad_range_array(ranges):
    cols = max(ranges.shape[-1], 1) if ranges.ndim == 2 else 1
    with pytest.raises(FormatError, match="ranges: expected finite"):
        oxford.encode_velodyne_png(ranges, np.zeros(ranges.shape), np.zeros(cols), np.arange(cols))


@pytest.mark.parametrize("azimuths, stamps", [
    ([0.0], [1, 2]), ([0.0, 1.0, 2.0], [1, 2]), ([0.0, np.nan], [1, 2]),
])
def test_png_encoder_rejects_each_bad_column_array(azimuths, stamps):
    with pytest.raises(FormatError, match=r"azimuths/timestamps: expected finite \(2,\) arrays"):
        oxford.encode_velodyne_png(np.ones((32, 2)), np.zeros((32, 2)), azimuths, stamps)


def test_png_row_angles_are_read_only():
    assert not oxford.PNG_ROW_ANGLES_RAD.flags.writeable
    with pytest.raises(ValueError):
        oxford.PNG_ROW_ANGLES_RAD[0] = 0.0


def test_png_rays_follow_the_head_when_given_its_spin_rate():
    az = np.array([0.0, 1.0, 4.0])
    e = oxford.PNG_ROW_ANGLES_RAD[:, None]
    want = np.stack([np.sin(az) * np.cos(e), -np.cos(az) * np.cos(e),
                     np.broadcast_to(np.sin(e), (32, 3))], axis=-1)
    np.testing.assert_allclose(oxford.png_ray_directions(az), want, atol=1e-15)  # the SDK
    rate = 20.0
    got = oxford.png_ray_directions(az, rate)
    # Laser k fires k * 1.152 us after the column's first: the head has turned on by then.
    turn_r = 2 * np.pi * rate * hdl32e.FIRING_OFFSETS_S_BY_LASER_ID[oxford.PNG_ROW_LASER_IDS]
    assert turn_r.max() == pytest.approx(2 * np.pi * rate * 31 * 1.152e-6, rel=1e-9)
    a = az[None, :] + turn_r[:, None]
    want_turned = np.stack([np.sin(a) * np.cos(e), -np.cos(a) * np.cos(e),
                            np.broadcast_to(np.sin(e), a.shape)], axis=-1)
    np.testing.assert_allclose(got, want_turned, atol=1e-15)
    assert np.abs(got - want).max() > 1e-3  # the turn is visible, not rounding


def test_png_points_drop_ranges_at_the_minimum_and_check_shapes():
    ranges = np.full((32, 2), 5.0)
    ranges[0, 0] = hdl32e.MIN_RANGE_M  # exactly the minimum: not a return
    ranges[1, 1] = hdl32e.MIN_RANGE_M + 1e-9
    scan = oxford.png_to_points(ranges, np.zeros((32, 2)), [0.0, 1.0])
    assert len(scan.points) == 63
    with pytest.raises(FormatError, match="ranges/intensities"):
        oxford.png_to_points(np.ones((32, 3)), np.zeros((32, 3)), [0.0, 1.0])
    with pytest.raises(FormatError, match="ranges/intensities"):
        oxford.png_to_points(np.ones((32, 2)), np.zeros((32, 3)), [0.0, 1.0])


def test_ins_csv_of_no_rows_and_a_nan_in_the_first_pose_column(tmp_path):
    path = tmp_path / "ins.csv"
    path.write_text(",".join(oxford.INS_COLUMNS) + "\n")
    ins = oxford.read_ins_csv(path)
    assert ins.timestamps.shape == (0,) and ins.poses.shape == (0, 4, 4) and ins.status == ()
    path.write_text(",".join(oxford.INS_COLUMNS) + "\n"
                    "1,OK,0,0,0,nan,620000.25,-110,30U,0,0,0,0.1,0.2,0.3\n")
    with pytest.raises(FormatError, match=r"ins\.csv: .*finite"):
        oxford.read_ins_csv(path)


@pytest.mark.parametrize("extra", [
    {"northing": np.zeros(3)}, {"roll": np.zeros(3)}, {"utm_zone": np.zeros(3)},  # not fillable
    {"latitude": np.zeros(2)},  # fillable, one value short
])
def test_ins_writer_fills_only_the_columns_it_does_not_derive(tmp_path, extra):
    ts, poses = utm_track(3, np.random.default_rng(1))
    path = tmp_path / "ins.csv"
    with pytest.raises(FormatError, match=r"extra\["):
        oxford.write_ins_csv(path, ts, poses, extra=extra)
    assert not path.exists()
    for name in ("latitude", "longitude", "altitude", "velocity_north", "velocity_east",
                 "velocity_down"):
        oxford.write_ins_csv(path, ts, poses, extra={name: np.full(3, 2.5)})
        with open(path, newline="") as handle:
            assert {float(r[name]) for r in csv.DictReader(handle)} == {2.5}


@pytest.mark.parametrize("values", [np.zeros(5), np.zeros((2, 3)), [0, 0, 0, 0, 0, np.inf]])
def test_extrinsics_writer_rejects_each_bad_input(tmp_path, values):
    path = tmp_path / "e.txt"
    with pytest.raises(FormatError, match=r"e\.txt: xyzrpy: expected six finite numbers"):
        oxford.write_extrinsics(path, values)
    assert not path.exists()


def test_extrinsics_path_and_round_trip(tmp_path):
    path = oxford.extrinsics_path(tmp_path, "velodyne_right")
    assert path == tmp_path / "extrinsics" / "velodyne_right.txt"
    path.parent.mkdir()
    oxford.write_extrinsics(path, PUBLISHED_EXTRINSICS["velodyne_right"])
    np.testing.assert_array_equal(oxford.read_extrinsics(path),
                                  oxford.extrinsic_pose("velodyne_right"))
