"""HDL-32E data packets in pcap files: our writer and reader round-trip, bad input is named."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from leader.data.formats import hdl32e_pcap as hp
from leader.errors import FormatError

T0_US = 1_894_708_800_000_000 + 3_599_999_000  # 1 ms before the top of an hour


def random_firings(rng: np.random.Generator, columns: int = 30) -> hp.Firings:
    distance = rng.uniform(1.0, 120.0, (32, columns))
    distance[rng.random((32, columns)) < 0.2] = 0.0  # no returns
    return hp.Firings(T0_US + np.rint(np.arange(columns) * 46.08).astype(np.int64),
                      np.mod(350.0 + 0.1659 * np.arange(columns), 360.0), distance,
                      rng.integers(0, 256, (32, columns)).astype(np.uint8))


def test_packets_round_trip_through_a_pcap_file(tmp_path: Path) -> None:
    firings = random_firings(np.random.default_rng(0))
    stream = hp.encode_packets(firings)
    assert len(stream.payload_p) == 3 and stream.payload_p.itemsize == 1206
    path = tmp_path / "a.pcap"
    assert hp.write_pcap(path, [stream, stream]) == 6
    assert path.stat().st_size == 24 + 6 * (16 + 1248)
    back = hp.read_pcap(path)
    assert np.array_equal(back.capture_us_p[:3], stream.capture_us_p)
    decoded = hp.decode_packets(hp.PacketStream(back.payload_p[:3], back.capture_us_p[:3]))
    n = firings.n_columns
    assert np.abs(decoded.distance_m_lc[:, :n] - firings.distance_m_lc).max() <= 0.001 + 1e-12
    assert np.array_equal(decoded.intensity_lc[:, :n], firings.intensity_lc)
    assert not decoded.distance_m_lc[:, n:].any()  # the padding blocks carry no returns
    az_err = np.mod(decoded.azimuth_deg_c[:n] - firings.azimuth_deg_c + 180, 360) - 180
    assert np.abs(az_err).max() <= 0.005 + 1e-9
    # the hour wrapped inside this stream: packet times still come back absolute
    assert np.array_equal(hp.packet_times_us(back)[:3], firings.time_us_c[::12])
    assert np.abs(decoded.time_us_c[:n] - firings.time_us_c).max() <= 1


def test_firing_points_interpolate_the_azimuth_to_each_laser() -> None:
    firings = random_firings(np.random.default_rng(1), 13)
    firings.distance_m_lc[:] = 10.0
    pts = hp.firing_points(firings)
    assert len(pts.points) == 32 * 13 and np.array_equal(pts.laser_id[:32], np.arange(32))
    az = np.degrees(np.arctan2(pts.points[:, 0], pts.points[:, 1])).reshape(13, 32)
    step = 0.1659 * np.arange(32) * 1.152 / 46.08
    turned = np.mod(az - firings.azimuth_deg_c[:, None] + 180, 360) - 180
    assert np.allclose(turned, step, atol=1e-9)


def test_revolutions_split_at_the_cut_and_at_pauses() -> None:
    n = 4340
    t = np.arange(n, dtype=np.int64) * 46
    t[2170:] += 1_000_000
    firings = hp.Firings(t, np.mod(270 + 0.1659 * np.arange(n), 360), np.zeros((32, n)),
                         np.zeros((32, n), np.uint8))
    assert hp.split_revolutions(firings) == [slice(0, 2170), slice(2170, n)]
    firings = hp.Firings(np.arange(n) * 46, firings.azimuth_deg_c, firings.distance_m_lc,
                         firings.intensity_lc)
    assert [s.start for s in hp.split_revolutions(firings, 0.0)] == [0, 543, 2713]


def test_bad_files_are_named(tmp_path: Path) -> None:
    good = tmp_path / "good.pcap"
    hp.write_pcap(good, [hp.encode_packets(random_firings(np.random.default_rng(2)))])
    data = good.read_bytes()
    cases = {"magic": b"\0\0\0\0" + data[4:],
             "linktype": data[:20] + struct.pack("<I", 101) + data[24:],
             "flag of block 0 of data packet 0": data[:24 + 16 + 42] + b"\0\0" + data[24 + 60:],
             "product_id": data[:24 + 1264 - 1] + b"\x22" + data[24 + 1264:],
             "record at byte": data[:-10]}
    for field, blob in cases.items():
        path = tmp_path / "bad.pcap"
        path.write_bytes(blob)
        with pytest.raises(FormatError, match=field) as info:
            hp.read_pcap(path)
        assert "bad.pcap" in str(info.value)


def test_frames_that_are_not_data_packets_are_skipped(tmp_path: Path) -> None:
    path = tmp_path / "mixed.pcap"
    stream = hp.encode_packets(random_firings(np.random.default_rng(3), 12))
    records = hp.pcap_records(stream)
    position = bytearray(records)
    position[16 + 36: 16 + 38] = struct.pack("!H", 8308)  # the position packet port
    path.write_bytes(hp.pcap_header() + bytes(position) + records)
    back = hp.read_pcap(path)
    assert len(back.payload_p) == 1 and back.payload_p.tobytes() == stream.payload_p.tobytes()
