"""Scans per second of the synthetic LiDAR pipeline against the bare ray cast of the same rays.

Per scan the pipeline builds the world rays of one HDL-32E revolution (32 x 2170 = 69,440
rays), casts them (Open3D), refines ranges in float64, draws range noise, ray drop and
intensities, and assembles the Scan; an optional ``writer(scan)`` hook runs inside the timed
loop: the rows "+ NCLT write" write every scan as ``velodyne_sync/<utime>.bin`` through
``leader.data.formats.nclt`` (5 mm records, atomic write with fsync) like the dataset
generator. The row "generator frame" is the generator's own per-frame path
(``synth.generate``): sensor poses from a trajectory at the sensor's pose knots (motion
distortion), the scan, the storable-range filter and the NCLT write. The bare cast is
``RaycastingScene.cast_rays`` on a prepared float32 ray tensor for the same pose, timed
interleaved with the pipeline in the same run so that machine load affects both alike.

    python benchmarks/bench_synth_scan.py [--preset tiny] [--scans 60] [--threads 2] [--cores 2]

``--cores`` pins the process to that many CPUs (Linux), so a bigger machine measures the
2-core figure; timings on a shared machine are indicative only.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from leader.data.formats import nclt
from synth.city import generate_city, preset
from synth.generate import KnotPoses, _knot_times, keep_storable
from synth.presets import dataset_preset
from synth.raycast import Open3DBackend
from synth.sensor import Scan, SensorModel
from synth.trajectory import Trajectory


def _poses(city, n: int) -> list[np.ndarray]:
    """Sensor poses 1.8 m above the first road, spread along it."""
    edge = max(city.roads.edges, key=lambda e: e.length)
    p = edge.centerline_p2
    s = np.linspace(0.1, 0.9, n)
    xy = p[0] + s[:, None] * (p[-1] - p[0])
    z = city.terrain.mesh_height(xy) + 1.8
    out = []
    for k in range(n):
        T = np.eye(4)
        yaw = 0.3 * k
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        T[:3, 3] = (xy[k, 0], xy[k, 1], z[k])
        out.append(T)
    return out


def _bare_tensor(backend: Open3DBackend, model: SensorModel, T: np.ndarray):
    rays = np.empty((model.n_rays, 6), dtype=np.float32)
    rays[:, :3] = T[:3, 3] - backend.offset
    rays[:, 3:] = model.dirs_local_r3 @ T[:3, :3].T
    return backend._o3c.Tensor.from_numpy(rays)


class NcltWriter:
    """Writes every scan as an NCLT velodyne_sync file into a temporary directory."""

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory(prefix="bench_synth_")
        self.count = 0

    def __call__(self, scan: Scan) -> None:
        self.count += 1
        nclt.write_velodyne_sync(Path(self._dir.name) / f"{self.count}.bin", scan.points_n3,
                                 scan.intensity_n, scan.laser_id_n)

    def close(self) -> None:
        self._dir.cleanup()


def run(preset_name: str, scans: int, threads: int,
        writer: Callable[[Scan], None] | None = None, motion: bool = False,
        generator: bool = False) -> dict:
    city = generate_city(preset(preset_name), 0)
    scene = city.scene()
    backend = Open3DBackend(scene, threads=threads)
    if generator:  # the generator's sensor: exact elevations, pose knots on 10 ms samples
        nclt_tiny = dataset_preset("nclt-tiny")
        model = SensorModel(nclt_tiny.beam(), nclt_tiny.sensor)
    else:
        model = SensorModel("hdl32e")
    poses = _poses(city, scans)
    traj = Trajectory(100_000 * np.arange(scans, dtype=np.int64), np.stack(poses)).resample(100)
    rng = np.random.default_rng(0)
    t_bare, t_full = [], []
    for k in range(-3, scans):  # three warm-up rounds
        T = poses[max(k, 0)]
        tensor = _bare_tensor(backend, model, T)
        t = time.perf_counter()
        backend._rs.cast_rays(tensor, nthreads=threads)
        bare = time.perf_counter() - t
        pose = (T, poses[min(max(k, 0) + 1, scans - 1)]) if motion else T
        t = time.perf_counter()
        if generator:  # the poses of synth.generate: knots along a trajectory
            pose = KnotPoses(traj, np.eye(4), 100_000 * max(k, 0), _knot_times(model))
        scan = model.scan(backend, pose, 0.0 if generator else 0.1 * k, rng)
        if generator:
            scan = keep_storable(scan, model)
        if writer is not None:
            writer(scan)
        full = time.perf_counter() - t
        if k >= 0:
            t_bare.append(bare)
            t_full.append(full)
    bare_ms, full_ms = 1e3 * float(np.median(t_bare)), 1e3 * float(np.median(t_full))
    return {"triangles": scene.n_triangles, "rays": model.n_rays, "bare_ms": bare_ms,
            "full_ms": full_ms, "scans_per_s": 1e3 / full_ms, "ratio": full_ms / bare_ms}


def _worker(barrier, queue, preset_name: str, scans: int, bare: bool) -> None:
    """One process of :func:`throughput`: single-threaded cast, the generator frame + write."""
    city = generate_city(preset(preset_name), 0)
    backend = Open3DBackend(city.scene(), threads=1)
    nclt_tiny = dataset_preset("nclt-tiny")
    model = SensorModel(nclt_tiny.beam(), nclt_tiny.sensor)
    poses = _poses(city, scans)
    traj = Trajectory(100_000 * np.arange(scans, dtype=np.int64), np.stack(poses)).resample(100)
    tensors = [_bare_tensor(backend, model, T) for T in poses] if bare else None
    writer = None if bare else NcltWriter()
    rng = np.random.default_rng(0)

    def frame(k: int) -> None:
        if bare:
            backend._rs.cast_rays(tensors[k], nthreads=1)
            return
        pose = KnotPoses(traj, np.eye(4), 100_000 * k, _knot_times(model))
        writer(keep_storable(model.scan(backend, pose, 0.0, rng), model))

    for k in range(3):  # warm-up
        frame(k)
    barrier.wait()
    t = time.perf_counter()
    for k in range(scans):
        frame(k)
    queue.put(time.perf_counter() - t)
    if writer is not None:
        writer.close()


def throughput(preset_name: str, scans: int, processes: int, bare: bool) -> float:
    """Scans per second of ``processes`` concurrent single-threaded workers (the generator's
    ``--workers`` mode): all scans over the slowest worker's time."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(processes), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(barrier, queue, preset_name, scans, bare))
             for _ in range(processes)]
    for p in procs:
        p.start()
    times = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return processes * scans / max(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--scans", type=int, default=60)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cores", type=int, default=2, help="pin to this many CPUs (0: no pinning)")
    ap.add_argument("--processes", type=int, default=2, help="worker processes (throughput)")
    args = ap.parse_args()
    if args.cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: args.cores]))
    writer = NcltWriter()
    a = (args.preset, args.scans, args.threads)
    rows = [("static pose", run(*a)),
            ("motion (pose pair)", run(*a, motion=True)),
            ("static + NCLT write", run(*a, writer=writer)),
            ("motion + NCLT write", run(*a, writer=writer, motion=True)),
            ("generator frame", run(*a, writer=writer, generator=True))]
    writer.close()
    print(f"preset {args.preset}, {rows[0][1]['triangles']} triangles, "
          f"{rows[0][1]['rays']} rays per scan, {args.threads} threads, median of {args.scans}")
    print(f"{'pipeline':<22} {'bare cast ms':>12} {'full scan ms':>12} {'scans/s':>8} "
          f"{'ratio':>6}")
    for name, r in rows:
        print(f"{name:<22} {r['bare_ms']:>12.2f} {r['full_ms']:>12.2f} {r['scans_per_s']:>8.1f} "
              f"{r['ratio']:>6.2f}")
    n = args.processes
    full = throughput(args.preset, args.scans, n, bare=False)
    bare = throughput(args.preset, args.scans, n, bare=True)
    print(f"{n} single-threaded worker processes (generator --workers {n}): generator frame "
          f"{full:.1f} scans/s, bare cast {bare:.1f} scans/s, ratio {bare / full:.2f}")
    print("goal: >= 50 scans/s and ratio <= 2.0 on 2 cores")


if __name__ == "__main__":
    main()
