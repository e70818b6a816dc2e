"""Sparse-op timings (forward + backward) on a scan-shaped voxel set, against MinkowskiEngine
when it is installed (measured side by side in the same run).

    python benchmarks/bench_sparse_ops.py [--repeats 20] [--channels 32]

Input: the first synthetic city scan (HDL-32E), cylindrically voxelized at 0.2 m / 1024 bins.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scan_inputs import city_scans, voxelized

from leader.sparse import (
    CoordinateSpace,
    SparseTensor,
    sparse_conv,
    sparse_conv_transpose,
    sparse_max_pool,
)


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def ours(coords_n4: torch.Tensor, c: int, repeats: int) -> dict[str, float]:
    """Median ms of each op; maps are built once per coordinate set as in a forward pass."""
    g = torch.Generator().manual_seed(0)
    space = CoordinateSpace(coords_n4, 1024)
    x1 = torch.randn(space.num(1), c, generator=g, requires_grad=True)
    x2 = torch.randn(space.num(2), 2 * c, generator=g, requires_grad=True)
    w3 = torch.randn(27, c, c, generator=g, requires_grad=True)
    w2 = torch.randn(8, c, 2 * c, generator=g, requires_grad=True)
    wt = torch.randn(8, 2 * c, c, generator=g, requires_grad=True)

    def run(op):
        def f():
            op().feats.square().sum().backward()
        return f

    def fresh_maps():
        s = CoordinateSpace(coords_n4, 1024)
        s.conv_map(1, 1, 3, 1, True)
        s.conv_map(1, 2, 2, 1, True)
        s.transpose_map(2, 1, 2, 1, True)

    return {
        "neighbour maps (k3 subm + k2s2 + transposed)": _median_ms(fresh_maps, repeats),
        f"submanifold k3 {c}->{c}": _median_ms(
            run(lambda: sparse_conv(SparseTensor(x1, space), w3, 3)), repeats),
        f"strided k2 s2 {c}->{2 * c}": _median_ms(
            run(lambda: sparse_conv(SparseTensor(x1, space), w2, 2, stride=2)), repeats),
        f"transposed k2 s2 {2 * c}->{c}": _median_ms(
            run(lambda: sparse_conv_transpose(SparseTensor(x2, space, 2), wt, 2, stride=2)),
            repeats),
        f"max-pool k2 s2 ({c} ch)": _median_ms(
            run(lambda: sparse_max_pool(SparseTensor(x1, space), 2, 2)), repeats),
    }


def minkowski(coords_n4: torch.Tensor, c: int, repeats: int) -> dict[str, float] | None:
    """The same ops in MinkowskiEngine (CPU), or None when it is not installed."""
    try:
        import MinkowskiEngine as ME  # noqa: N817
    except ImportError:
        return None
    feats = torch.randn(coords_n4.shape[0], c, requires_grad=True)
    x = ME.SparseTensor(feats, coordinates=coords_n4.int())
    conv3 = ME.MinkowskiConvolution(c, c, 3, dimension=3)
    conv2 = ME.MinkowskiConvolution(c, 2 * c, 2, stride=2, dimension=3)
    pool = ME.MinkowskiMaxPooling(2, stride=2, dimension=3)
    up = ME.MinkowskiConvolutionTranspose(2 * c, c, 2, stride=2, dimension=3)

    def run(f):
        return lambda: f().F.square().sum().backward()

    return {
        f"submanifold k3 {c}->{c}": _median_ms(run(lambda: conv3(x)), repeats),
        f"strided k2 s2 {c}->{2 * c}": _median_ms(run(lambda: conv2(x)), repeats),
        f"transposed k2 s2 {2 * c}->{c}": _median_ms(run(lambda: up(conv2(x))), repeats),
        f"max-pool k2 s2 ({c} ch)": _median_ms(run(lambda: pool(x)), repeats),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--channels", type=int, default=32)
    args = ap.parse_args()
    coords_m3, _ = voxelized(city_scans(1)[0])
    coords_n4 = torch.cat([torch.zeros(len(coords_m3), 1, dtype=torch.int64),
                           torch.from_numpy(coords_m3)], dim=1)
    print(f"input: {len(coords_m3)} voxels, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    a = ours(coords_n4, args.channels, args.repeats)
    b = minkowski(coords_n4, args.channels, args.repeats)
    print(f"{'op (forward + backward)':48s} {'leader ms':>10s} {'ME ms':>8s} {'ratio':>7s}")
    for name, ms in a.items():
        me = None if b is None else b.get(name)
        tail = f"{me:8.1f} {ms / me:7.2f}" if me else f"{'-':>8s} {'-':>7s}"
        print(f"{name:48s} {ms:10.1f} {tail}")
    if b is None:
        print("MinkowskiEngine not installed: no side-by-side ratio in this run")


if __name__ == "__main__":
    main()
