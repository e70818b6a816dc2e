"""HDL-32E pcap files byte by byte: what the writer puts at each offset of the HDL-32E user's
manual, the libpcap file format and RFC 791/768, read back with struct and literal constants,
not with the module's own tables; and the reader's branches for the files other tools write
(nanosecond stamps, big-endian, IP options, frames that are not data packets)."""

from __future__ import annotations

import dataclasses
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from leader.data.formats import hdl32e_pcap as hp
from leader.errors import FormatError

T0_US = 1_894_708_800_000_000 + 1_234_567  # 1.234567 s past the top of an hour
SEQUENCE_US = 46.08  # one firing sequence (manual)


def firings(columns: int = 12, start_deg: float = 10.0, step_deg: float = 0.17,
            seed: int = 0) -> hp.Firings:
    rng = np.random.default_rng(seed)
    distance = np.round(rng.uniform(1.0, 100.0, (32, columns)), 3)
    return hp.Firings(T0_US + np.rint(np.arange(columns) * SEQUENCE_US).astype(np.int64),
                      np.mod(start_deg + step_deg * np.arange(columns), 360.0), distance,
                      rng.integers(0, 256, (32, columns)).astype(np.uint8))


def pcap_bytes(f: hp.Firings, tmp_path: Path) -> bytes:
    path = tmp_path / "one.pcap"
    hp.write_pcap(path, [hp.encode_packets(f)])
    return path.read_bytes()


def rfc1071_sum(header: bytes) -> int:
    total = 0
    for (word,) in struct.iter_unpack("!H", header):
        total += word
        total = (total & 0xFFFF) + (total >> 16)
    return total


def test_the_file_header_is_classic_libpcap_microseconds_ethernet(tmp_path):
    data = pcap_bytes(firings(), tmp_path)
    assert data[:4] == bytes.fromhex("d4c3b2a1")  # 0xa1b2c3d4, little-endian
    assert struct.unpack("<HHiIII", data[4:24]) == (2, 4, 0, 0, 65535, 1)
    assert len(data) == 24 + 16 + 1248


def test_the_record_and_frame_headers_are_what_the_sensor_sends(tmp_path):
    data = pcap_bytes(firings(), tmp_path)
    ts_sec, ts_usec, incl, orig = struct.unpack("<IIII", data[24:40])
    end_us = T0_US + round(12 * SEQUENCE_US)  # the end of the packet's last firing sequence
    assert (ts_sec, ts_usec) == divmod(end_us, 1_000_000) and incl == orig == 1248
    frame = data[40:]
    assert frame[:6] == b"\xff" * 6 and frame[6:9] == bytes.fromhex("607688")
    assert frame[12:14] == b"\x08\x00"
    ip = frame[14:34]
    version_ihl, tos, total, ident, flags, ttl, proto, _, src, dst = struct.unpack(
        "!BBHHHBBH4s4s", ip)
    assert (version_ihl, tos, total, ident, flags, ttl, proto) == (0x45, 0, 1234, 0, 0x4000, 64,
                                                                  17)
    assert src == bytes([192, 168, 1, 201]) and dst == b"\xff" * 4
    assert rfc1071_sum(ip) == 0xFFFF  # a valid header checksum sums to all ones
    assert struct.unpack("!HHHH", frame[34:42]) == (2368, 2368, 1214, 0)


def test_the_payload_bytes_follow_the_manual(tmp_path):
    f = firings()
    payload = pcap_bytes(f, tmp_path)[40 + 42:]
    assert len(payload) == 1206
    for b in range(12):
        block = payload[100 * b: 100 * (b + 1)]
        assert block[:2] == b"\xff\xee"
        assert struct.unpack("<H", block[2:4])[0] == round(f.azimuth_deg_c[b] * 100)
        for laser in (0, 1, 31):
            distance, intensity = struct.unpack("<HB", block[4 + 3 * laser: 7 + 3 * laser])
            assert distance == round(f.distance_m_lc[laser, b] / 0.002)
            assert intensity == f.intensity_lc[laser, b]
    assert struct.unpack("<I", payload[1200:1204])[0] == 1_234_567  # us past the hour
    assert payload[1204:] == b"\x37\x21"  # strongest return, HDL-32E


def test_a_last_packet_continues_the_azimuth_at_the_last_step_without_returns(tmp_path):
    f = firings(columns=14, start_deg=359.0, step_deg=0.2)
    stream = hp.encode_packets(f)
    azimuth = stream.payload_p["blocks"]["azimuth"].reshape(-1)
    expected = np.rint(np.mod(359.0 + 0.2 * np.arange(24), 360.0) * 100) % 36000
    assert np.array_equal(azimuth, expected)
    assert not stream.payload_p["blocks"]["lasers"]["distance"].reshape(24, 32)[14:].any()


def test_the_ipv4_checksum_folds_every_carry():
    rng = np.random.default_rng(4)
    # random headers, and two whose sums carry exactly once (0x1fffe) and twice in a row
    crafted = [b"\xff\xff" * 2 + bytes(16), b"\xff\xff" * 9 + b"\x00\x09"]
    for blob in crafted + [rng.integers(0, 256, 20, dtype=np.uint8).tobytes()
                           for _ in range(200)]:
        header = bytearray(blob)
        header[10:12] = struct.pack("!H", hp._ipv4_checksum(bytes(header[:10]) + b"\0\0"
                                                           + bytes(header[12:])))
        assert rfc1071_sum(bytes(header)) == 0xFFFF


def test_azimuths_outside_one_turn_are_wrapped_into_the_field():
    f = firings(columns=3)
    g = dataclasses.replace(f, azimuth_deg_c=np.array([-0.5, 359.996, 725.25]))
    assert hp.encode_packets(g).payload_p["blocks"]["azimuth"][0, :3].tolist() == \
        [35950, 0, 525]


def test_the_firings_and_the_streams_are_read_only():
    f = firings(columns=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.time_us_c = f.time_us_c  # type: ignore[misc]
    stream = hp.encode_packets(f)
    with pytest.raises(dataclasses.FrozenInstanceError):
        stream.capture_us_p = stream.capture_us_p  # type: ignore[misc]


def test_the_encoder_bounds_are_the_fields_widths():
    hp.encode_packets(firings(columns=2))  # the fewest columns that give an azimuth step
    with pytest.raises(FormatError, match="firings"):
        hp.encode_packets(firings(columns=1))
    f = firings(columns=3)
    f.distance_m_lc[0, 0] = 65535 * 0.002  # the largest distance a uint16 of 2 mm holds
    assert hp.encode_packets(f).payload_p["blocks"]["lasers"]["distance"].max() == 65535
    for bad in (65536 * 0.002, -0.002):
        g = firings(columns=3)
        g.distance_m_lc[1, 1] = bad
        with pytest.raises(FormatError, match="distance_m_lc") as info:
            hp.encode_packets(g)
        lo, hi = map(float, re.search(r"got \[(.*), (.*)\]$", str(info.value)).groups())
        assert abs(lo - g.distance_m_lc.min()) <= 0.001 and abs(hi - g.distance_m_lc.max()) \
            <= 0.001  # the range in metres


def _record(frame: bytes, sec: int, frac: int, order: str = "<") -> bytes:
    return struct.pack(order + "IIII", sec, frac, len(frame), len(frame)) + frame


def _frame(payload: bytes, options: bytes = b"", proto: int = 17, port: int = 2368,
           ethertype: bytes = b"\x08\x00") -> bytes:
    ihl = 5 + len(options) // 4
    ip = struct.pack("!BBHHHBBH4s4s", 0x40 | ihl, 0, 4 * ihl + 8 + len(payload), 0, 0, 64,
                     proto, 0, bytes(4), b"\xff" * 4) + options
    udp = struct.pack("!HHHH", port, port, 8 + len(payload), 0)
    return b"\xff" * 6 + bytes(6) + ethertype + ip + udp + payload


def test_nanosecond_and_big_endian_files_give_the_same_capture_times(tmp_path):
    payload = hp.encode_packets(firings()).payload_p.tobytes()
    sec, usec = 1_894_708_801, 234_567
    files = {
        "ns": struct.pack("<IHHiIII", 0xA1B23C4D, 2, 4, 0, 0, 65535, 1)
        + _record(_frame(payload), sec, usec * 1000 + 999),
        "be": struct.pack(">IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, 1)
        + _record(_frame(payload), sec, usec, ">"),
        "be_ns": struct.pack(">IHHiIII", 0xA1B23C4D, 2, 4, 0, 0, 65535, 1)
        + _record(_frame(payload), sec, usec * 1000 + 1, ">"),
    }
    for name, blob in files.items():
        path = tmp_path / f"{name}.pcap"
        path.write_bytes(blob)
        back = hp.read_pcap(path)
        assert back.capture_us_p.tolist() == [sec * 1_000_000 + usec], name
        assert back.payload_p.tobytes() == payload, name


def test_the_reader_finds_the_payload_behind_ip_options_and_skips_other_frames(tmp_path):
    payload = hp.encode_packets(firings()).payload_p.tobytes()
    frames = [_frame(payload, options=b"\x01" * 8),  # IHL 7: the UDP header moves by 8
              _frame(payload, proto=6),  # TCP
              _frame(payload, ethertype=b"\x86\xdd"),  # IPv6
              _frame(payload, port=8308),  # a position packet's port
              _frame(payload[:-1]),  # not 1206 bytes
              _frame(payload)[:41],  # shorter than the three headers
              _frame(payload)[:38],  # cut inside the UDP header
              _frame(payload)[:24]]  # cut inside the IP header
    path = tmp_path / "mixed.pcap"
    path.write_bytes(hp.pcap_header() + b"".join(_record(f, 7, k) for k, f in enumerate(frames)))
    back = hp.read_pcap(path)
    assert back.capture_us_p.tolist() == [7_000_000]
    assert back.payload_p.tobytes() == payload


def test_a_record_of_no_bytes_at_the_end_of_the_file_is_skipped(tmp_path):
    data = pcap_bytes(firings(), tmp_path)
    path = tmp_path / "empty_last.pcap"
    path.write_bytes(data + _record(b"", 9, 0))
    assert hp.read_pcap(path).payload_p.tobytes() == hp.read_pcap(
        tmp_path / "one.pcap").payload_p.tobytes()


def test_a_bad_magic_names_its_four_bytes(tmp_path):
    path = tmp_path / "magic.pcap"
    path.write_bytes(bytes.fromhex("0badf00d") + pcap_bytes(firings(), tmp_path)[4:])
    with pytest.raises(FormatError, match=r"pcap magic.*got 0badf00d$"):
        hp.read_pcap(path)


def test_a_short_record_header_is_named_with_its_offset_and_size(tmp_path):
    data = pcap_bytes(firings(), tmp_path)
    path = tmp_path / "short.pcap"
    path.write_bytes(data + b"\0" * 10)
    with pytest.raises(FormatError, match=rf"record header at byte {len(data)}.*16 bytes.*10"):
        hp.read_pcap(path)


def test_the_packet_checks_accept_exactly_the_manuals_values():
    good = hp.encode_packets(firings()).payload_p
    hp.check_packets(good)
    last = good.copy()
    last["return_mode"] = 0x38  # last return: the same layout
    last["blocks"]["azimuth"][0, 3] = 35999
    hp.check_packets(last)
    cases = {"return_mode": ("return_mode", 0x39), "product_id": ("product_id", 0x22)}
    for name, (field, value) in cases.items():
        bad = good.copy()
        bad[field] = value
        with pytest.raises(FormatError, match=rf"{name}.*got {hex(value)}"):
            hp.check_packets(bad)
    bad = good.copy()
    bad["blocks"]["azimuth"][0, 5] = 36000
    with pytest.raises(FormatError, match=r"block azimuth.*got 36000"):
        hp.check_packets(bad)
    bad = good.copy()
    bad["blocks"]["flag"][0, 2] = 0xEEFE
    with pytest.raises(FormatError, match=r"flag of block 2 of data packet 0.*0xeefe"):
        hp.check_packets(bad)


def test_packet_times_take_the_hour_from_the_capture_time():
    payload = hp.encode_packets(firings()).payload_p
    hour = 1_894_708_800_000_000
    stamps = np.array([hour + 1_234_567, hour + 1_234_567 + 553])  # at the capture; after it
    stream = hp.PacketStream(np.concatenate([payload, payload]), stamps)
    assert hp.packet_times_us(stream).tolist() == [hour + 1_234_567, hour + 1_234_567]
    # a capture just past the next hour stamps the packet in the hour before
    late = hp.PacketStream(payload, np.array([hour + 3_600_000_000 + 10]))
    assert hp.packet_times_us(late).tolist() == [hour + 1_234_567]


def test_decoding_gives_each_block_its_own_time_azimuth_and_returns():
    f = firings()
    back = hp.decode_packets(hp.encode_packets(f))
    assert np.array_equal(back.time_us_c - T0_US, np.rint(np.arange(12) * SEQUENCE_US))
    assert np.allclose(back.azimuth_deg_c, np.round(f.azimuth_deg_c, 2), atol=1e-9)
    assert np.allclose(back.distance_m_lc, f.distance_m_lc, atol=0.001 + 1e-12)


def test_points_lie_at_their_range_and_their_lasers_elevation():
    f = firings(columns=3)
    f.distance_m_lc[:, 1] = 0.0  # no returns in the middle column
    f.distance_m_lc[5, 2] = 0.002  # the shortest return still counts
    scan = hp.firing_points(f)
    assert len(scan.points) == 2 * 32 and scan.laser_id.tolist() == 2 * list(range(32))
    r = np.concatenate([f.distance_m_lc[:, 0], f.distance_m_lc[:, 2]])
    assert np.allclose(np.linalg.norm(scan.points, axis=1), r, rtol=1e-12)
    # the manual's elevations: -30.67 deg to +10.67 deg in steps of 4/3, ids interleaved
    sorted_deg = (-92.0 + 4.0 * np.arange(32)) / 3.0
    by_id = np.empty(32)
    by_id[0::2], by_id[1::2] = sorted_deg[:16], sorted_deg[16:]
    assert np.allclose(scan.points[:, 2] / r, np.sin(np.radians(np.tile(by_id, 2))),
                       atol=1e-12)


def test_the_last_column_turns_with_the_step_before_it_and_a_single_column_does_not():
    f = firings(columns=3, start_deg=20.0, step_deg=0.4)
    az = hp.firing_azimuths_deg(f)
    fraction = np.arange(32) * 1.152 / SEQUENCE_US
    assert np.allclose(az[:, 2], 20.8 + 0.4 * fraction, atol=1e-9)
    # across the 360 deg wrap, and a last column that turns with the step before it, not one
    # further back
    g = hp.Firings(np.arange(4) * 46, np.array([359.5, 359.8, 0.2, 0.7]),
                   np.ones((32, 4)), np.zeros((32, 4), np.uint8))
    az = hp.firing_azimuths_deg(g)
    for column, step in ((0, 0.3), (1, 0.4), (2, 0.5), (3, 0.5)):
        assert np.allclose(az[:, column], g.azimuth_deg_c[column] + step * fraction, atol=1e-9)
    one = hp.firing_azimuths_deg(f.columns(slice(0, 1)))
    assert np.allclose(one[:, 0], 20.0, atol=1e-12)


def test_revolutions_split_at_pauses_longer_than_one_and_a_half_sequences_only():
    n = 40
    t = np.arange(n, dtype=np.int64) * 46
    az = 100.0 + 0.16 * np.arange(n)
    az[20] = az[19]  # a stalled head repeats an azimuth: not a new revolution
    quiet = hp.Firings(t, az, np.zeros((32, n)), np.zeros((32, n), np.uint8))
    assert hp.split_revolutions(quiet) == [slice(0, n)]
    assert hp.split_revolutions(quiet.columns(slice(0, 0))) == []
    for pause_us, split in ((69, False), (70, True), (100, True)):
        t2 = t.copy()
        t2[30:] += pause_us - 46  # columns 29 and 30 are pause_us apart
        f = hp.Firings(t2, az, quiet.distance_m_lc, quiet.intensity_lc)
        expected = [slice(0, 30), slice(30, n)] if split else [slice(0, n)]
        assert hp.split_revolutions(f) == expected, pause_us
