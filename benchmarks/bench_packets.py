"""Scans per second of the packet writers next to the generator's scan, side by side.

Per frame of the tiny city (the generator's sensor: nclt-tiny's HDL-32E at 10 Hz, 2170
columns): the simulated revolution (``SensorModel.scan`` on motion-distorted knot poses plus
the storable-range filter, as ``synth.output.generate.simulate_frame`` does), then its
HDL-32E data packets as a pcap piece (``scan_packets`` + ``write_pcap``: 181 packets, atomic
write) and its NCLT velodyne_hits packets (``hits_packets`` + ``write_velodyne_hits``). Each
step is timed per frame, interleaved, so machine load affects all alike; the table gives
medians and the writers' throughput as a multiple of the generator's (> 1: not the
bottleneck).

    python benchmarks/bench_packets.py [--scans 40] [--threads 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from leader.data.formats import hdl32e_pcap, nclt
from synth.motion.trajectory import Trajectory
from synth.output.generate import KnotPoses, _knot_times, keep_storable
from synth.output.packets import hits_packets, scan_packets
from synth.output.presets import dataset_preset
from synth.sensor.model import Scan, SensorModel
from synth.sensor.raycast import Open3DBackend
from synth.world.city import generate_city, preset


def _trajectory(city, n: int) -> Trajectory:
    """Poses 1.8 m above the longest road, 0.1 s apart, turning 0.3 rad per scan."""
    edge = max(city.roads.edges, key=lambda e: e.length)
    p = edge.centerline_p2
    s = np.linspace(0.1, 0.9, n)
    xy = p[0] + s[:, None] * (p[-1] - p[0])
    z = city.terrain.mesh_height(xy) + 1.8
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    yaw = 0.3 * np.arange(n)
    poses[:, 0, 0], poses[:, 0, 1] = np.cos(yaw), -np.sin(yaw)
    poses[:, 1, 0], poses[:, 1, 1] = np.sin(yaw), np.cos(yaw)
    poses[:, :3, 3] = np.column_stack([xy, z])
    return Trajectory(100_000 * np.arange(n, dtype=np.int64), poses).resample(100)


def _timed(fn, *args) -> tuple[float, object]:
    t = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t, out


def _simulate(model: SensorModel, backend: Open3DBackend, pose: KnotPoses,
              rng: np.random.Generator) -> Scan:
    return keep_storable(model.scan(backend, pose, 0.0, rng), model)


def _write_pcap(path: Path, scan: Scan, model: SensorModel, t_us: int) -> None:
    hdl32e_pcap.write_pcap(path, [scan_packets(scan, model, t_us)])


def _write_hits(path: Path, scan: Scan, model: SensorModel, t_us: int) -> None:
    nclt.write_velodyne_hits(path, hits_packets(scan, model, t_us))


def run(scans: int, threads: int) -> dict[str, float]:
    city = generate_city(preset("tiny"), 0)
    backend = Open3DBackend(city.scene(), threads=threads)
    p = dataset_preset("nclt-tiny")
    model = SensorModel(p.beam(), p.sensor)
    traj, rng = _trajectory(city, scans + 1), np.random.default_rng(0)
    times: dict[str, list[float]] = {"generator scan": [], "pcap packets": [], "hits packets": []}
    with tempfile.TemporaryDirectory(prefix="bench_packets_") as tmp:
        for k in range(-2, scans):  # two warm-up rounds
            t_us = 100_000 * max(k, 0)
            pose = KnotPoses(traj, np.eye(4), t_us, _knot_times(model))
            dt_scan, scan = _timed(_simulate, model, backend, pose, rng)
            dt_pcap, _ = _timed(_write_pcap, Path(tmp) / f"{k}.pcap", scan, model, t_us)
            dt_hits, _ = _timed(_write_hits, Path(tmp) / f"{k}.hits", scan, model, t_us)
            if k >= 0:
                for name, dt in zip(times, (dt_scan, dt_pcap, dt_hits), strict=True):
                    times[name].append(dt)
    return {name: float(np.median(v)) for name, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=40)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    medians = run(args.scans, args.threads)
    scan_s = medians["generator scan"]
    print(f"{'step':<16} {'ms/scan':>8} {'scans/s':>8} {'x generator':>12}")
    for name, s in medians.items():
        print(f"{name:<16} {1e3 * s:8.2f} {1 / s:8.1f} {scan_s / s:12.1f}")


if __name__ == "__main__":
    main()
