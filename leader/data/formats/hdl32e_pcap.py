"""Velodyne HDL-32E data packets (the sensor's UDP output) in libpcap files, read and write.

A data packet is a 1206-byte UDP payload (HDL-32E user's manual): 12 firing blocks of 100
bytes, each a flag ``0xEEFF`` (bytes FF EE), the azimuth of the block's first firing as a
little-endian uint16 in 0.01 deg, and 32 x (distance uint16 in 2 mm units, 0 = no return;
intensity uint8) in laser id order, which is the firing order; then a uint32 timestamp of the
packet's first firing in microseconds past the top of the hour, and two factory bytes, the
return mode (0x37 strongest) and the product id (0x21 HDL-32E). A block is one firing
sequence (46.08 us); laser k of it fires k * 1.152 us after the first one.

Points (the manual's frame, which is the sensor frame S of the simulator: x forward, y left,
z up): x = r cos(w) sin(a), y = r cos(w) cos(a), z = r sin(w), with w the elevation of the
laser and a its azimuth, clockwise from +y seen from above. The head turns while a block
fires, so :func:`firing_points` places laser k at a + (a_next - a) * k * 1.152 / 46.08, the
azimuth interpolated to its own firing time (a_next: the next block's azimuth; the last block
of a stream uses the step before it).

Frames: Ethernet II (broadcast destination, ethertype IPv4), IPv4 (192.168.1.201 ->
255.255.255.255, the sensor's defaults; id 0, don't fragment, TTL 64), UDP 2368 -> 2368
(checksum 0: none, as the sensor sends them); 1248 bytes. File: the classic libpcap format
(magic 0xa1b2c3d4 little-endian, version 2.4, linktype 1 Ethernet), a record per packet
stamped with its capture time (the end of its last firing sequence). The reader also takes
nanosecond and big-endian files, skips what is not an HDL-32E data packet to port 2368 (e.g.
position packets), and rebuilds absolute packet times from the capture time's hour.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from leader.data.formats import hdl32e
from leader.data.formats.base import F64, I64, PathLike, Scan, format_error
from leader.io import atomic_open

BLOCKS_PER_PACKET = 12
PAYLOAD_BYTES = 1206
BLOCK_FLAG = 0xEEFF
AZIMUTH_UNIT_DEG = 0.01
DISTANCE_UNIT_M = 0.002
RETURN_MODE_STRONGEST = 0x37
SINGLE_RETURN_MODES = (0x37, 0x38)  # strongest, last: the same block layout
PRODUCT_HDL32E = 0x21
DATA_PORT = 2368
HOUR_US = 3_600_000_000

LASER_DTYPE = np.dtype([("distance", "<u2"), ("intensity", "u1")])
BLOCK_DTYPE = np.dtype([("flag", "<u2"), ("azimuth", "<u2"),
                        ("lasers", LASER_DTYPE, (hdl32e.N_LASERS,))])
PAYLOAD_DTYPE = np.dtype([("blocks", BLOCK_DTYPE, (BLOCKS_PER_PACKET,)), ("timestamp", "<u4"),
                          ("return_mode", "u1"), ("product_id", "u1")])
assert PAYLOAD_DTYPE.itemsize == PAYLOAD_BYTES

PCAP_MAGIC_US, PCAP_MAGIC_NS = 0xA1B2C3D4, 0xA1B23C4D
PCAP_HEADER = struct.Struct("<IHHiIII")  # magic, 2, 4, zone, sigfigs, snaplen, linktype
PCAP_HEADER_BYTES = PCAP_HEADER.size
LINKTYPE_ETHERNET = 1
SOURCE_MAC = bytes.fromhex("607688000001")  # Velodyne's OUI 60:76:88
SOURCE_IP, DEST_IP = bytes([192, 168, 1, 201]), bytes([255, 255, 255, 255])
RECORD_DTYPE = np.dtype([("ts_sec", "<u4"), ("ts_usec", "<u4"), ("incl_len", "<u4"),
                         ("orig_len", "<u4"), ("headers", "u1", (42,)),
                         ("payload", PAYLOAD_DTYPE)])


@dataclass(frozen=True)
class Firings:
    """Firing sequences (columns, C) of one sensor: what its data packets carry.

    ``time_us_c`` absolute microseconds of each column's first firing, ``azimuth_deg_c`` its
    azimuth (degrees, clockwise from +y), ``distance_m_lc`` (32, C) by laser id (0: no
    return), ``intensity_lc`` (32, C) uint8.
    """

    time_us_c: I64
    azimuth_deg_c: F64
    distance_m_lc: F64
    intensity_lc: NDArray[np.uint8]

    @property
    def n_columns(self) -> int:
        return len(self.time_us_c)

    def columns(self, index: slice) -> Firings:
        return Firings(self.time_us_c[index], self.azimuth_deg_c[index],
                       self.distance_m_lc[:, index], self.intensity_lc[:, index])


@dataclass(frozen=True)
class PacketStream:
    """Data packets (P) with the capture time of each (absolute microseconds)."""

    payload_p: np.ndarray  # PAYLOAD_DTYPE
    capture_us_p: I64


# ----------------------------------------------------------------------------- encoding
def _padded(values_c: np.ndarray, n: int, axis: int = -1) -> np.ndarray:
    """``values`` with zeros appended along ``axis`` up to ``n`` entries."""
    pad = [(0, 0)] * values_c.ndim
    pad[axis] = (0, n - values_c.shape[axis])
    return np.pad(values_c, pad)


def encode_packets(firings: Firings) -> PacketStream:
    """Firings -> data packets of 12 blocks each. A last packet that the columns do not fill
    continues the azimuth at the last column step with no returns (distance 0)."""
    C = firings.n_columns
    if C < 2 or firings.distance_m_lc.shape != (hdl32e.N_LASERS, C):
        raise format_error(None, "firings", f"(32, C >= 2) distances for {C} columns",
                           f"shape {firings.distance_m_lc.shape}")
    P = -(-C // BLOCKS_PER_PACKET)
    n = P * BLOCKS_PER_PACKET
    step = firings.azimuth_deg_c[-1] - firings.azimuth_deg_c[-2]
    azimuth = np.concatenate([firings.azimuth_deg_c, firings.azimuth_deg_c[-1]
                              + step * np.arange(1, n - C + 1)])
    distance = np.rint(firings.distance_m_lc / DISTANCE_UNIT_M)
    if distance.min() < 0 or distance.max() > 65535:
        lo, hi = distance.min() * DISTANCE_UNIT_M, distance.max() * DISTANCE_UNIT_M
        raise format_error(None, "distance_m_lc", "distances in [0, 131.07] m", f"[{lo}, {hi}]")
    payload = np.zeros(P, PAYLOAD_DTYPE)
    blocks = payload["blocks"]  # (P, 12) view; packets are 1206 bytes apart: no flat view
    blocks["flag"] = BLOCK_FLAG
    centideg = np.rint(np.mod(azimuth, 360.0) / AZIMUTH_UNIT_DEG).astype(np.int64) % 36000
    blocks["azimuth"] = centideg.reshape(P, BLOCKS_PER_PACKET)
    per_block = (P, BLOCKS_PER_PACKET, hdl32e.N_LASERS)
    blocks["lasers"]["distance"] = _padded(distance, n).T.reshape(per_block)
    blocks["lasers"]["intensity"] = _padded(firings.intensity_lc, n).T.reshape(per_block)
    first_us = np.asarray(firings.time_us_c, np.int64)[::BLOCKS_PER_PACKET]
    payload["timestamp"] = first_us % HOUR_US
    payload["return_mode"] = RETURN_MODE_STRONGEST
    payload["product_id"] = PRODUCT_HDL32E
    end_us = round(BLOCKS_PER_PACKET * hdl32e.FIRING_SEQUENCE_S * 1e6)
    return PacketStream(payload, first_us + end_us)


def _ipv4_checksum(header: bytes) -> int:
    total = sum(struct.unpack(f"!{len(header) // 2}H", header))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return ~total & 0xFFFF


def frame_headers() -> bytes:
    """Ethernet + IPv4 + UDP headers (42 bytes) of every data packet."""
    ip_len, udp_len = 20 + 8 + PAYLOAD_BYTES, 8 + PAYLOAD_BYTES
    ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, ip_len, 0, 0x4000, 64, 17, 0, SOURCE_IP, DEST_IP)
    ip = ip[:10] + struct.pack("!H", _ipv4_checksum(ip)) + ip[12:]
    udp = struct.pack("!HHHH", DATA_PORT, DATA_PORT, udp_len, 0)
    return b"\xff" * 6 + SOURCE_MAC + b"\x08\x00" + ip + udp


def pcap_header() -> bytes:
    return PCAP_HEADER.pack(PCAP_MAGIC_US, 2, 4, 0, 0, 65535, LINKTYPE_ETHERNET)


def pcap_records(stream: PacketStream) -> bytes:
    """The pcap records (no file header) of ``stream``."""
    records = np.zeros(len(stream.payload_p), RECORD_DTYPE)
    records["ts_sec"], records["ts_usec"] = np.divmod(stream.capture_us_p, 1_000_000)
    records["incl_len"] = records["orig_len"] = RECORD_DTYPE.itemsize - 16
    records["headers"] = np.frombuffer(frame_headers(), np.uint8)
    records["payload"] = stream.payload_p
    return records.tobytes()


def write_pcap(path: PathLike, streams: Iterable[PacketStream]) -> int:
    """Write the packets of ``streams`` into one pcap file atomically; returns the count."""
    count = 0
    with atomic_open(path, "wb") as handle:
        handle.write(pcap_header())
        for stream in streams:
            handle.write(pcap_records(stream))
            count += len(stream.payload_p)
    return count


# ----------------------------------------------------------------------------- reading
def _pcap_layout(path: PathLike, header: bytes) -> tuple[str, int]:
    """(byte order, microseconds per capture-time unit) of a pcap file header."""
    if len(header) < PCAP_HEADER_BYTES:
        raise format_error(path, "pcap header", f"{PCAP_HEADER_BYTES} bytes", len(header))
    for order in "<>":
        magic, *_, linktype = struct.unpack(order + "IHHiIII", header)
        if magic in (PCAP_MAGIC_US, PCAP_MAGIC_NS):
            if linktype != LINKTYPE_ETHERNET:
                raise format_error(path, "pcap linktype", "1 (Ethernet)", linktype)
            return order, (1 if magic == PCAP_MAGIC_US else 1000)
    raise format_error(path, "pcap magic", "0xa1b2c3d4 or 0xa1b23c4d (either byte order)",
                       header[:4].hex())


def _data_payload(frame: bytes) -> bytes | None:
    """The UDP payload of an Ethernet frame if it is a 1206-byte packet to port 2368."""
    if len(frame) < 14 + 20 + 8 or frame[12:14] != b"\x08\x00" or frame[23] != 17:
        return None
    udp = 14 + (frame[14] & 0x0F) * 4
    port, length = struct.unpack("!HH", frame[udp + 2: udp + 6])
    if port != DATA_PORT or length != 8 + PAYLOAD_BYTES:
        return None
    payload = frame[udp + 8: udp + 8 + PAYLOAD_BYTES]
    return payload if len(payload) == PAYLOAD_BYTES else None


def read_pcap(path: PathLike) -> PacketStream:
    """The HDL-32E data packets of a pcap file (other frames are skipped), checked."""
    data = Path(path).read_bytes()
    order, divisor = _pcap_layout(path, data[:PCAP_HEADER_BYTES])
    record = struct.Struct(order + "IIII")
    payloads, captures, offset = [], [], PCAP_HEADER_BYTES
    while offset < len(data):
        if offset + record.size > len(data):
            raise format_error(path, f"record header at byte {offset}", "16 bytes",
                               len(data) - offset)
        sec, frac, incl, _ = record.unpack_from(data, offset)
        frame = data[offset + record.size: offset + record.size + incl]
        if len(frame) != incl:
            raise format_error(path, f"record at byte {offset}", f"{incl} bytes", len(frame))
        offset += record.size + incl
        if (payload := _data_payload(frame)) is not None:
            payloads.append(payload)
            captures.append(sec * 1_000_000 + frac // divisor)
    stream = PacketStream(np.frombuffer(b"".join(payloads), PAYLOAD_DTYPE).copy(),
                          np.asarray(captures, np.int64))
    check_packets(stream.payload_p, path)
    return stream


def check_packets(payload_p: np.ndarray, path: PathLike | None = None) -> None:
    """Flags, factory bytes and azimuth range of every packet, or FormatError."""
    blocks = payload_p["blocks"]
    bad = np.argwhere(blocks["flag"] != BLOCK_FLAG)
    if len(bad):
        (p, b) = bad[0]
        raise format_error(path, f"flag of block {b} of data packet {p}", "0xEEFF",
                           hex(int(blocks["flag"][p, b])))
    checks = (("product_id", (PRODUCT_HDL32E,)), ("return_mode", SINGLE_RETURN_MODES))
    for field, allowed in checks:
        values = payload_p[field]
        if len(values) and not np.isin(values, allowed).all():
            got = values[~np.isin(values, allowed)][0]
            raise format_error(path, f"{field} of the data packets",
                               " or ".join(hex(a) for a in allowed), hex(int(got)))
    if len(blocks) and blocks["azimuth"].max() >= 36000:
        raise format_error(path, "block azimuth", "< 36000 (0.01 deg)",
                           int(blocks["azimuth"].max()))


def packet_times_us(stream: PacketStream) -> I64:
    """Absolute time of each packet's first firing: the capture time's hour + the packet's
    microseconds past the hour (one hour less when that lies after the capture)."""
    hour = stream.capture_us_p // HOUR_US * HOUR_US
    t = hour + stream.payload_p["timestamp"].astype(np.int64)
    return np.where(t > stream.capture_us_p, t - HOUR_US, t)


def decode_packets(stream: PacketStream) -> Firings:
    """Data packets -> firings, block by block (block b fires b * 46.08 us after the packet)."""
    blocks = stream.payload_p["blocks"].reshape(-1)
    offsets_us = np.arange(BLOCKS_PER_PACKET) * hdl32e.FIRING_SEQUENCE_S * 1e6
    time_us = (packet_times_us(stream)[:, None] + np.rint(offsets_us)[None, :].astype(np.int64))
    return Firings(time_us.reshape(-1), blocks["azimuth"] * AZIMUTH_UNIT_DEG,
                   blocks["lasers"]["distance"].T * DISTANCE_UNIT_M,
                   blocks["lasers"]["intensity"].T.copy())


def firing_azimuths_deg(firings: Firings) -> F64:
    """(32, C) azimuth of every firing, interpolated to its time within the block."""
    step = np.mod(np.diff(firings.azimuth_deg_c), 360.0)
    step = np.append(step, step[-1] if len(step) else 0.0)
    fraction_l = hdl32e.FIRING_OFFSETS_S_BY_LASER_ID / hdl32e.FIRING_SEQUENCE_S
    return firings.azimuth_deg_c[None, :] + fraction_l[:, None] * step[None, :]


def firing_points(firings: Firings) -> Scan:
    """Points of the returns (distance > 0), column by column, lasers in firing order."""
    a = np.radians(firing_azimuths_deg(firings)).T
    w = np.radians(hdl32e.ELEVATIONS_DEG_BY_LASER_ID)[None, :]
    r = firings.distance_m_lc.T
    valid = r > 0
    xyz = np.stack([r * np.cos(w) * np.sin(a), r * np.cos(w) * np.cos(a),
                    r * np.sin(w) * np.ones_like(a)], axis=-1)
    laser = np.broadcast_to(np.arange(hdl32e.N_LASERS, dtype=np.uint8), r.shape)
    return Scan(xyz[valid], firings.intensity_lc.T[valid], laser[valid].copy())


def split_revolutions(firings: Firings, cut_deg: float | None = None) -> list[slice]:
    """Column ranges of the revolutions: a new one starts where the azimuth passes ``cut_deg``
    (default: the first column's azimuth) or after a pause longer than 1.5 firing sequences."""
    if firings.n_columns == 0:
        return []
    cut = float(firings.azimuth_deg_c[0] if cut_deg is None else cut_deg)
    past = np.mod(firings.azimuth_deg_c - cut, 360.0)
    gap = np.diff(firings.time_us_c) > 1.5 * hdl32e.FIRING_SEQUENCE_S * 1e6
    starts = np.flatnonzero((past[1:] < past[:-1]) | gap) + 1
    edges = [0, *starts.tolist(), firings.n_columns]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]
