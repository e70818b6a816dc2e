"""`leader check` by default (sizes + a 20-scan sample) against `--deep` (every scan parsed),
side by side in one run, on NCLT-layout copies of growing size.

    python benchmarks/bench_check.py [--scans 200 1000] [--points 60000] [--rounds 3]

Each copy has two training and two test sequences of ``--scans`` velodyne_sync scans of
``--points`` points (an NCLT scan holds ~50-70k), written into a temporary folder; the two
modes alternate ``--rounds`` times on the same copy (the page cache is warm for both) and the
median of each is reported with the ratio.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from leader.check import CheckConfig, run_check  # noqa: E402
from leader.data.formats import ground_truth_h5, nclt, splits  # noqa: E402
from leader.data.specs import load_spec  # noqa: E402
from leader.geometry.se3 import make_pose, rot_z  # noqa: E402

SPEC = load_spec("synthetic-nclt")


def write_copy(root: Path, scans: int, points: int) -> None:
    rng = np.random.default_rng(0)
    cloud = rng.uniform(-60, 60, (points, 3))
    seqs = SPEC.train[:2] + SPEC.test[:2]
    for i, seq in enumerate(seqs):
        stamps = 10**15 + i * 10**10 + 200_000 * np.arange(scans)
        poses = np.stack([make_pose(rot_z(0.01 * k), [0.5 * k, 0.2 * i, 0.0])
                          for k in range(scans)])
        for t in stamps:
            nclt.write_velodyne_sync(SPEC.scan_path(root, seq, int(t)), cloud)
        ground_truth_h5.write_sgloc_h5(SPEC.ground_truth_path(root, seq), stamps, poses)
    splits.write_split(SPEC.split_path(root, "train"), seqs[:2])
    splits.write_split(SPEC.split_path(root, "test"), seqs[2:])


def timed(root: Path, deep: bool) -> float:
    t0 = time.perf_counter()
    report = run_check(SPEC, root, CheckConfig(deep=deep, progress=False))
    assert report.ok, report.of(report.findings[0].severity)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, nargs="+", default=[200, 1000])
    parser.add_argument("--points", type=int, default=60_000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    print("| scans per sequence | scans | default s | deep s | deep / default |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    for scans in args.scans:
        with tempfile.TemporaryDirectory() as tmp:
            write_copy(Path(tmp), scans, args.points)
            times: dict[bool, list[float]] = {False: [], True: []}
            for _ in range(args.rounds):
                for deep in (False, True):
                    times[deep].append(timed(Path(tmp), deep))
            fast, deep = (statistics.median(times[d]) for d in (False, True))
            print(f"| {scans} | {4 * scans} | {fast:.2f} | {deep:.2f} | {deep / fast:.1f} |")


if __name__ == "__main__":
    main()
