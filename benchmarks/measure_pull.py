"""How far relocalized poses are pulled towards the training scans (a generalisation check).

    python benchmarks/measure_pull.py --dataset synthetic-nclt --root DATA --errors EVAL/errors.csv

For every frame of ``leader eval``'s errors.csv: o, the horizontal offset from the true sensor
position to the nearest training scan's, and e, the horizontal position error. The pull is e
projected on o / |o|: 0 when the error does not prefer the training drives, |o| when the pose
lands on the nearest training scan. Printed: the mean pull against the mean offset (their
ratio), and the part of the error across that direction, overall and by offset.
"""

from __future__ import annotations

import argparse
import csv
import itertools
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from leader.data.sequence import split_frames
from leader.data.specs import load_spec

BINS_M = (0.0, 0.5, 1.0, 1.5, 2.5, np.inf)


def pull_components(true_n2: np.ndarray, pred_n2: np.ndarray, train_m2: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(|o|, pull, error across o) per frame; o from each true position to its nearest
    training position."""
    _, nearest_n = cKDTree(train_m2).query(true_n2)  # a tree: NCLT has ~10^5 training scans
    offset_n2 = train_m2[nearest_n] - true_n2
    dist_n = np.linalg.norm(offset_n2, axis=1)
    unit_n2 = offset_n2 / np.maximum(dist_n, 1e-12)[:, None]
    err_n2 = pred_n2 - true_n2
    pull_n = (err_n2 * unit_n2).sum(axis=1)
    across_n = np.linalg.norm(err_n2 - pull_n[:, None] * unit_n2, axis=1)
    return dist_n, pull_n, across_n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--root", type=Path, required=True)
    ap.add_argument("--errors", type=Path, required=True, help="errors.csv of leader eval")
    args = ap.parse_args()
    spec = load_spec(args.dataset)
    train_m2 = np.array([f.pose_44[:2, 3] for f in split_frames(spec, args.root, "train")])
    truth = {(f.sequence, f.timestamp): f.pose_44[:2, 3]
             for f in split_frames(spec, args.root, "test")}
    with args.errors.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    missing = [r["sequence"] + "/" + r["timestamp"] for r in rows
               if (r["sequence"], int(r["timestamp"])) not in truth]
    if missing:
        raise SystemExit(f"{args.errors}: {len(missing)} rows (sequence/timestamp), e.g. "
                         f"{missing[0]}, are not test frames of {args.root}")
    true_n2 = np.array([truth[(r["sequence"], int(r["timestamp"]))] for r in rows])
    pred_n2 = np.array([[float(r["x"]), float(r["y"])] for r in rows])
    dist_n, pull_n, across_n = pull_components(true_n2, pred_n2, train_m2)
    err_n = np.linalg.norm(pred_n2 - true_n2, axis=1)
    print(f"{args.errors}: {len(rows)} frames; offset to the nearest training scan median "
          f"{np.median(dist_n):.3f} m; pull mean {pull_n.mean():.3f} m = "
          f"{pull_n.mean() / dist_n.mean():.2f} x the mean offset; horizontal error median "
          f"{np.median(err_n):.3f} m, across the offset {np.median(across_n):.3f} m")
    for lo, hi in itertools.pairwise(BINS_M):
        m = (dist_n >= lo) & (dist_n < hi)
        if m.any():
            print(f"  offset {lo:.1f}-{hi:.1f} m: {m.sum():3d} frames, pull mean "
                  f"{pull_n[m].mean():.3f} m, error median {np.median(err_n[m]):.3f} m")


if __name__ == "__main__":
    main()
