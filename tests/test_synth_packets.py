"""The generator's sensor output as the sensor sends it: the pcap, decoded by a parser written
here from the HDL-32E manual (struct only, not our reader), and NCLT's velodyne_hits.bin give
the points of the velodyne_sync scans of the same revolutions."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from leader.data.formats import hdl32e, nclt
from synth.cli import synth_command
from synth.motion.mounts import nclt_points
from synth.output import generate as gen
from synth.output.packets import rebuild_sync_scans

FRAMES = 2
SEQ = "2030-01-15"
DISTANCE_UNIT, AZIMUTH_UNIT = 0.002, 0.01  # m, deg (the manual)
#: Largest azimuth error of a decoded laser: half an azimuth unit on the block azimuth, plus the
#: interpolated share (31 * 1.152 / 46.08 of a block step) of one unit on the rounded step.
AZIMUTH_TOL = AZIMUTH_UNIT / 2 + 31 * 1.152 / 46.08 * AZIMUTH_UNIT + 1e-9


def manual_decode(path: Path) -> list[dict]:
    """Every packet of a pcap: its time, block azimuths, distances, intensities (manual)."""
    data = path.read_bytes()
    magic, _, _, _, _, _, linktype = struct.unpack_from("<IHHiIII", data, 0)
    assert (magic, linktype) == (0xA1B2C3D4, 1)
    packets, offset = [], 24
    while offset < len(data):
        sec, usec, incl, orig = struct.unpack_from("<IIII", data, offset)
        frame = data[offset + 16: offset + 16 + incl]
        offset += 16 + incl
        assert incl == orig == 1248 and frame[12:14] == b"\x08\x00"  # Ethernet II, IPv4
        assert frame[14] == 0x45 and frame[23] == 17  # IPv4 without options, UDP
        assert struct.unpack_from("!HH", frame, 36) == (2368, 8 + 1206)  # dst port, length
        payload = frame[42:]
        blocks = []
        for b in range(12):
            flag, azimuth = struct.unpack_from("<HH", payload, 100 * b)
            assert flag == 0xEEFF
            lasers = [struct.unpack_from("<HB", payload, 100 * b + 4 + 3 * k) for k in range(32)]
            blocks.append((azimuth, lasers))
        timestamp, mode, product = struct.unpack_from("<IBB", payload, 1200)
        assert (mode, product) == (0x37, 0x21)
        packets.append({"capture_us": sec * 10**6 + usec, "timestamp": timestamp,
                        "blocks": blocks})
    return packets


def manual_points(packets: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xyz, intensity, laser) of every return: laser k at the block azimuth plus k * 1.152 /
    46.08 of the step to the next block (the last block: the step before it)."""
    blocks = [b for p in packets for b in p["blocks"]]
    azimuth = np.array([a for a, _ in blocks]) * AZIMUTH_UNIT
    step = np.mod(np.diff(azimuth), 360.0)
    step = np.append(step, step[-1])
    xyz, inten, laser = [], [], []
    for j, (_, lasers) in enumerate(blocks):
        for k, (dist, intensity) in enumerate(lasers):
            if dist == 0:
                continue
            a = np.radians(azimuth[j] + step[j] * k * 1.152 / 46.08)
            w = np.radians(hdl32e.ELEVATIONS_DEG_BY_LASER_ID[k])
            r = dist * DISTANCE_UNIT
            xyz.append((r * np.cos(w) * np.sin(a), r * np.cos(w) * np.cos(a), r * np.sin(w)))
            inten.append(intensity)
            laser.append(k)
    return np.array(xyz), np.array(inten), np.array(laser)


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("packets")
    gen.generate(gen.make_config("nclt-tiny", 0, max_frames=FRAMES,
                                 formats=("nclt", "pcap", "native")), root, progress=False)
    return root


def test_pcap_decodes_to_the_sync_scans(root: Path) -> None:
    packets = manual_decode(root / SEQ / "velodyne.pcap")
    per_frame = -(-2170 // 12)
    assert len(packets) == FRAMES * per_frame
    times, paths = nclt.list_sync_scans(root, SEQ)
    for k, (t, path) in enumerate(zip(times, paths, strict=True)):
        revolution = packets[k * per_frame: (k + 1) * per_frame]
        assert revolution[0]["timestamp"] == t % 3_600_000_000  # us past the hour
        assert revolution[0]["capture_us"] // 3_600_000_000 == t // 3_600_000_000
        xyz, inten, laser = manual_points(revolution)
        sync = nclt.read_velodyne_sync(path)
        sync_n3 = nclt_points(sync.points)  # the file is z down (FLIP S), as NCLT's
        assert len(xyz) == len(sync_n3) > 20_000
        assert np.array_equal(laser, sync.laser_id) and np.array_equal(inten, sync.intensity)
        exact = np.load(root / "native" / SEQ / "velodyne" / f"{t}.npz")["points_n3"]
        r = np.linalg.norm(exact, axis=1)
        assert np.abs(np.linalg.norm(xyz, axis=1) - r).max() <= DISTANCE_UNIT / 2 + 1e-9
        az = np.degrees(np.arctan2(xyz[:, 0], xyz[:, 1]) - np.arctan2(exact[:, 0], exact[:, 1]))
        az = np.abs(np.mod(az + 180, 360) - 180)
        assert az.max() <= AZIMUTH_TOL
        assert az[laser == 0].max() <= AZIMUTH_UNIT / 2 + 1e-9  # the block azimuth itself
        assert np.median(az[laser == 31]) < 0.004  # not 0.13 deg: the firing times are modelled
        bound = DISTANCE_UNIT / 2 + r * np.radians(AZIMUTH_TOL) + 0.0025 * np.sqrt(3)
        assert np.all(np.linalg.norm(xyz - sync_n3, axis=1) <= bound)


def test_hits_packets_are_the_sync_scans_packet_by_packet(root: Path) -> None:
    hits = list(nclt.iter_velodyne_hits(root / SEQ / "velodyne_hits.bin"))
    per_frame = -(-2170 // 12)
    assert len(hits) == FRAMES * per_frame
    times, paths = nclt.list_sync_scans(root, SEQ)
    model_period_us = 1e5 / 2170  # 10 Hz, 2170 columns
    for k, (t, path) in enumerate(zip(times, paths, strict=True)):
        revolution = hits[k * per_frame: (k + 1) * per_frame]
        stamps = np.array([h.utime for h in revolution])
        assert np.array_equal(stamps, t + np.rint(np.arange(per_frame) * 12 * model_period_us))
        sync = nclt.read_velodyne_sync(path)
        for field in ("points", "intensity", "laser_id"):
            joined = np.concatenate([getattr(h.scan, field) for h in revolution])
            assert np.array_equal(joined, getattr(sync, field)), field
        assert max(len(h.scan.points) for h in revolution) <= 12 * 32
    assert not list(root.rglob("*.parts"))  # the per-frame pieces are gone


def test_pcap_rebuilds_the_sync_scans(root: Path, tmp_path: Path) -> None:
    rebuilt = rebuild_sync_scans(root / SEQ / "velodyne.pcap", tmp_path, progress=False)
    _, paths = nclt.list_sync_scans(root, SEQ)
    assert [p.name for p in rebuilt] == [p.name for p in paths]
    for mine, theirs in zip(rebuilt, paths, strict=True):
        a, b = nclt.read_velodyne_sync(mine), nclt.read_velodyne_sync(theirs)
        assert np.array_equal(a.laser_id, b.laser_id)
        r = np.linalg.norm(b.points, axis=1)
        gap = np.linalg.norm(a.points - b.points, axis=1)
        assert np.all(gap <= DISTANCE_UNIT / 2 + r * np.radians(AZIMUTH_TOL) + 0.005 * np.sqrt(3))



def test_the_cli_rebuilds_scans_from_a_pcap(root: Path, tmp_path: Path) -> None:
    app = typer.Typer()
    app.command("synth")(synth_command)
    app.command("other")(lambda: None)  # two commands: "synth" stays a subcommand
    runner = CliRunner()
    result = runner.invoke(app, ["synth", "--from-pcap", str(root / SEQ / "velodyne.pcap"),
                                 "--out", str(tmp_path), "--no-progress"])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "velodyne_sync").glob("*.bin"))) == FRAMES
    missing = runner.invoke(app, ["synth", "--out", str(tmp_path)])
    assert missing.exit_code != 0 and "--preset" in missing.output
