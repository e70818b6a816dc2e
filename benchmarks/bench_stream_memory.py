"""Peak memory of training on 100 and on 1,000 scans: streamed cache against samples in memory.

Each (mode, scans) run is a fresh process that trains the tiny network for one epoch (batch 16)
on a cache of small synthetic scans (20 distinct scans written under as many names as asked,
so that building the cache stays fast; every name is its own file, read from disk per step).
Reports the training process's peak RSS (ru_maxrss) and the largest of its loader workers'.

    nice .venv/bin/python benchmarks/bench_stream_memory.py [--scans 100 1000]
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

DISTINCT = 20


def _make_cache(folder: Path, n: int):
    import numpy as np

    from leader.data.cache import CacheEntry, SampleCache
    from leader.data.learning import prepare_sample, save_sample
    from leader.geometry.se3 import make_pose, rot_z
    from leader.preprocess import PreprocessConfig
    from tests import scenes

    pre = PreprocessConfig(rectifier="none")
    center = np.zeros(3)
    base = [prepare_sample(scenes.scan(seed=k, columns=32, max_range=20.0),
                           make_pose(rot_z(0.3 * k), [3.0 * k, 0.0, 0.0]), pre, center, 16)
            for k in range(DISTINCT)]
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        save_sample(folder / f"s{i}.npz", base[i % DISTINCT])
    return SampleCache(folder, tuple(CacheEntry(f"s{i}", i, 0) for i in range(n))), pre, center


def run_one(mode: str, n: int, tmp: Path) -> dict:
    import torch

    from leader.data.stream import CachedSamples, LoaderConfig
    from leader.train import TrainConfig, train
    from leader.train.trainer import TrainExtras

    torch.set_num_threads(1)  # memory, not speed: no thread pool to oversubscribe
    cache, pre, center = _make_cache(tmp / "cache", n)
    data = (CachedSamples(cache) if mode == "stream" else
            [cache.load(i) for i in range(len(cache))])
    config = TrainConfig(preset="tiny", epochs=1, batch_size=16, lr=1e-3, coordinate_scale=10.0)
    train(config, data, pre, center, tmp / "run", progress=False,
          extras=TrainExtras(loader=LoaderConfig(workers=2)))
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {"mode": mode, "scans": n, "peak_rss_mb": round(me, 1),
            "worker_peak_rss_mb": round(kids, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--modes", nargs="+", default=["stream", "memory"])
    ap.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        tmp = Path(tempfile.mkdtemp(prefix="leader-mem-"))
        try:
            print(json.dumps(run_one(args.one[0], int(args.one[1]), tmp)))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return
    rows = []
    for mode in args.modes:
        for n in args.scans:
            out = subprocess.run([sys.executable, __file__, "--one", mode, str(n)],
                                 capture_output=True, text=True, check=True)
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(rows[-1], flush=True)
    for mode in args.modes:
        peaks = {r["scans"]: r["peak_rss_mb"] for r in rows if r["mode"] == mode}
        lo, hi = min(peaks), max(peaks)
        print(f"{mode}: peak RSS {hi} scans / {lo} scans = {peaks[hi] / peaks[lo]:.2f}x")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
