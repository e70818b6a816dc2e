"""Can the loader feed a GPU? Scans per second from the cache to a collated batch (2 workers),
next to the tiny and full networks' training step on the same batches, in one run.

Realistic inputs: HDL-32E scans in a procedural city (benchmarks/scan_inputs.py), preprocessed
once, written to a cache under ``--entries`` names. Loader rows: plain (read + collate), with
the neighbour maps of each network built in the workers (what CPU training uses). Step rows:
median forward + backward + Adam step of a batch, maps included (none kept).

    nice .venv/bin/python benchmarks/bench_stream_throughput.py [--batch 4 --entries 48]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def _cache(folder: Path, entries: int, distinct: int):
    import numpy as np

    from benchmarks.scan_inputs import city_scans
    from leader.data.cache import CacheEntry, SampleCache
    from leader.data.learning import prepare_sample, save_sample
    from leader.preprocess import PreprocessConfig

    pre = PreprocessConfig()
    samples = [prepare_sample(s, np.eye(4), pre, np.zeros(3), 16) for s in city_scans(distinct)]
    for i in range(entries):
        save_sample(folder / f"s{i}.npz", samples[i % distinct])
    return SampleCache(folder, tuple(CacheEntry(f"s{i}", i, 0) for i in range(entries)))


def loader_rate(cache, batch: int, workers: int, spaces) -> float:
    """Scans per second through a DataLoader epoch (after the workers have started)."""
    import torch

    from leader.data.stream import CachedSamples, LoaderConfig, make_loader
    from leader.train.sampler import DistributedBatchSampler

    data = CachedSamples(cache, spaces=spaces)
    sampler = DistributedBatchSampler(len(cache), batch, 0)
    loader = make_loader(data, sampler, LoaderConfig(workers=workers), torch.device("cpu"))
    it = iter(loader)
    next(it)  # worker start-up is not throughput
    t0, n = time.perf_counter(), 0
    for b in it:
        n += len(b)
    return n / (time.perf_counter() - t0)


def step_seconds(preset: str, cache, batch: int, repeats: int) -> tuple[float, object]:
    """Median training-step seconds of ``preset`` on the first batches, and its map keys."""
    import statistics

    import torch

    from leader.data.batch import batch_samples
    from leader.data.stream import SpaceBuilder
    from leader.model import LeaderNet, make_config
    from leader.train.sources import record_map_keys
    from leader.train.step import batch_loss

    model = LeaderNet(make_config(preset)).train()
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    times = []
    for r in range(repeats):
        samples = [cache.load((r * batch + j) % len(cache)) for j in range(batch)]
        t0 = time.perf_counter()
        spaces = [model.scan_space(torch.from_numpy(s.coords_m3)) for s in samples]
        loss = batch_loss(model, batch_samples(samples, spaces), "trr").per_scan_b.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    net = model.config
    keys = record_map_keys(model, cache.load(0))
    return statistics.median(times), SpaceBuilder(net.projection.azimuth_bins,
                                                  net.encoder.cyclic, keys)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--entries", type=int, default=48)
    ap.add_argument("--distinct", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="leader-tput-") as tmp:
        cache = _cache(Path(tmp), args.entries, args.distinct)
        m = sum(cache.load(i).coords_m3.shape[0] for i in range(args.distinct)) / args.distinct
        print(f"{m:.0f} voxels per scan on average, batch {args.batch}, "
              f"{args.workers} workers")
        plain = loader_rate(cache, args.batch, args.workers, None)
        print(f"loader, read + collate: {plain:.1f} scans/s")
        for preset in ("tiny", "full"):
            step, spaces = step_seconds(preset, cache, args.batch, args.repeats)
            rate = loader_rate(cache, args.batch, args.workers, spaces)
            print(f"{preset}: training step {1000 * step:.0f} ms = "
                  f"{args.batch / step:.1f} scans/s; loader with its maps built in the workers "
                  f"{rate:.1f} scans/s")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    main()
