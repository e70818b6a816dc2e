"""Scans per second of the synthetic LiDAR pipeline against the bare ray cast of the same rays.

Per scan the pipeline builds the world rays of one HDL-32E revolution (32 x 2170 = 69,440
rays), casts them (Open3D), refines ranges in float64, draws range noise, ray drop and
intensities, and assembles the Scan; an optional ``writer(scan)`` hook runs inside the timed
loop: the rows "+ NCLT write" write every scan as ``velodyne_sync/<utime>.bin`` through
``leader.data.formats.nclt`` (5 mm records, atomic write with fsync). These rows time each scan
and its bare cast interleaved (medians). The bare cast is ``RaycastingScene.cast_rays`` on a
prepared float32 ray tensor for the same pose.

The row "generator frame" is the generator's own frame loop
(``synth.output.generate.write_frames``):
sensor poses from a trajectory at the sensor's pose knots (motion distortion), the scan, the
storable-range filter, and the NCLT write handed to a ``WriteBehind`` thread as the generator
does. Because writes overlap the next scan, it is timed as whole phases: N bare casts, then the
N generator frames including the final wait for the writes, alternated (ABAB) so that machine
load affects both alike; the ratio is of the phase means. The worker-process throughput runs
the same loop in ``--processes`` single-threaded processes (the generator's ``--workers``).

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
from leader.io import WriteBehind
from synth.motion.trajectory import Trajectory
from synth.output.generate import KnotPoses, _knot_times, _single_threaded_blas, keep_storable
from synth.output.presets import dataset_preset
from synth.sensor.model import Scan, SensorModel
from synth.sensor.raycast import Open3DBackend
from synth.world.city import generate_city, preset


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
    rays[:, 3:] = np.matmul(model.dirs_local_cl3, T[:3, :3].T).reshape(-1, 3)  # no big gemm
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


def _setup(preset_name: str, scans: int, threads: int, generator: bool):
    city = generate_city(preset(preset_name), 0)
    backend = Open3DBackend(city.scene(), threads=threads)
    if generator:  # the generator's sensor: exact elevations, pose knots on 10 ms samples
        nclt_tiny = dataset_preset("nclt-tiny")
        model = SensorModel(nclt_tiny.beam(), nclt_tiny.sensor)
    else:
        model = SensorModel("hdl32e")
    poses = _poses(city, scans)
    return backend, model, poses


def run(preset_name: str, scans: int, threads: int,
        writer: Callable[[Scan], None] | None = None, motion: bool = False) -> dict:
    """Per-scan medians, each scan timed right after the bare cast of its rays."""
    backend, model, poses = _setup(preset_name, scans, threads, generator=False)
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
        scan = model.scan(backend, pose, 0.1 * k, rng)
        if writer is not None:
            writer(scan)
        full = time.perf_counter() - t
        if k >= 0:
            t_bare.append(bare)
            t_full.append(full)
    bare_ms, full_ms = 1e3 * float(np.median(t_bare)), 1e3 * float(np.median(t_full))
    return {"triangles": backend.scene.n_triangles, "rays": model.n_rays, "bare_ms": bare_ms,
            "full_ms": full_ms, "scans_per_s": 1e3 / full_ms, "ratio": full_ms / bare_ms}


class GeneratorLoop:
    """The frame loop of ``synth.output.generate.write_frames`` on benchmark poses, and the bare
    casts of the same frames' rays."""

    def __init__(self, preset_name: str, scans: int, threads: int) -> None:
        self.backend, self.model, poses = _setup(preset_name, scans, threads, generator=True)
        self.threads, self.scans = threads, scans
        times = 100_000 * np.arange(scans, dtype=np.int64)
        self.traj = Trajectory(times, np.stack(poses)).resample(100)
        self.tensors = [_bare_tensor(self.backend, self.model, T) for T in poses]
        self.writer = NcltWriter()
        self.rng = np.random.default_rng(0)

    def frames(self) -> float:
        """Seconds for all frames, writes included (the generator's write-behind)."""
        t = time.perf_counter()
        with WriteBehind() as behind:
            for k in range(self.scans):
                pose = KnotPoses(self.traj, np.eye(4), 100_000 * k, _knot_times(self.model))
                scan = keep_storable(self.model.scan(self.backend, pose, 0.0, self.rng),
                                     self.model)
                behind.submit(self.writer, scan)
        return time.perf_counter() - t

    def bare(self) -> float:
        t = time.perf_counter()
        for tensor in self.tensors:
            self.backend._rs.cast_rays(tensor, nthreads=self.threads)
        return time.perf_counter() - t

    def close(self) -> None:
        self.writer.close()


def generator_phases(preset_name: str, scans: int, threads: int, rounds: int = 2) -> dict:
    """Mean ms per scan of the bare-cast and generator phases, alternated ``rounds`` times."""
    loop = GeneratorLoop(preset_name, scans, threads)
    loop.bare(), loop.frames()  # warm-up
    t_bare = t_full = 0.0
    for _ in range(rounds):
        t_bare += loop.bare()
        t_full += loop.frames()
    loop.close()
    n = rounds * scans
    bare_ms, full_ms = 1e3 * t_bare / n, 1e3 * t_full / n
    return {"bare_ms": bare_ms, "full_ms": full_ms, "scans_per_s": 1e3 / full_ms,
            "ratio": full_ms / bare_ms}


def _worker(barrier, queue, preset_name: str, scans: int, bare: bool) -> None:
    """One process of :func:`throughput`: the generator loop, single-threaded cast."""
    loop = GeneratorLoop(preset_name, scans, threads=1)
    phase = loop.bare if bare else loop.frames
    phase()  # warm-up
    barrier.wait()
    queue.put(phase())
    loop.close()


def throughput(preset_name: str, scans: int, processes: int, bare: bool) -> float:
    """Scans per second of ``processes`` concurrent single-threaded workers (the generator's
    ``--workers`` mode, single-threaded BLAS like its pool): all scans over the slowest
    worker's time."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(processes), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(barrier, queue, preset_name, scans, bare))
             for _ in range(processes)]
    with _single_threaded_blas():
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
            ("generator frame", generator_phases(*a))]
    writer.close()
    print(f"preset {args.preset}, {rows[0][1]['triangles']} triangles, "
          f"{rows[0][1]['rays']} rays per scan, {args.threads} threads, {args.scans} scans "
          "(medians; generator frame: means of alternated phases)")
    print(f"{'pipeline':<22} {'bare cast ms':>12} {'full scan ms':>12} {'scans/s':>8} "
          f"{'ratio':>6}")
    for name, r in rows:
        print(f"{name:<22} {r['bare_ms']:>12.2f} {r['full_ms']:>12.2f} {r['scans_per_s']:>8.1f} "
              f"{r['ratio']:>6.2f}")
    n = args.processes
    rates = [throughput(args.preset, args.scans, n, bare=b) for b in (False, True, False, True)]
    full, bare = 2 / (1 / rates[0] + 1 / rates[2]), 2 / (1 / rates[1] + 1 / rates[3])
    print(f"{n} single-threaded worker processes (generator --workers {n}): generator frame "
          f"{full:.1f} scans/s, bare cast {bare:.1f} scans/s, ratio {bare / full:.2f}")
    print("goal: >= 50 scans/s and ratio <= 2.0 on 2 cores")


if __name__ == "__main__":
    main()
