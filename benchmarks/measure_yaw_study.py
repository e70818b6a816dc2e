"""The demo's yaw study over many test frames, with the ground fit in the canonical frame and
in the sensor frame, side by side (a check of exact yaw equivariance, not a timing).

    python benchmarks/measure_yaw_study.py --dataset synthetic-nclt --root DATA \
        --checkpoint RUN/train/model.pt [--every 6] [--phase-passes 4]

For every ``--every``-th test frame, the scan is turned by each of the demo's yaw-study angles
(one encoder stride, 90, 180, 1 deg, half a stride, 33.3 deg) and relocalized; the pose change
is measured against the exactly turned pose of the unturned scan (``leader.eval.yaw``). Printed
per ground-fit frame: the largest and the median change over all frames and angles, and how
many frame-angle pairs move the pose by more than 1 mm and by more than the demo's 0.25 m.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from leader.data.sequence import split_frames
from leader.data.specs import load_spec
from leader.demo import yaw_angles_deg
from leader.eval.yaw import yaw_study
from leader.relocalizer import InferenceConfig, Relocalizer

BOUND_M = 0.25  # the bound on the pose change of any listed turn


def pose_changes(reloc: Relocalizer, scans: list[np.ndarray]) -> np.ndarray:
    """(frames, angles, 2): translation m and rotation deg change of every turn of every scan."""
    angles = yaw_angles_deg(reloc.preprocess)
    return np.array([[(r.pose_translation_change_m, r.pose_rotation_change_deg)
                      for r in yaw_study(reloc, xyzi, angles)] for xyzi in scans])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", default="synthetic-nclt")
    ap.add_argument("--root", required=True)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--every", type=int, default=6)
    ap.add_argument("--phase-passes", type=int, default=4)
    args = ap.parse_args()
    spec = load_spec(args.dataset)
    frames = split_frames(spec, args.root, "test")[:: args.every]
    scans = []
    for frame in frames:
        scan = spec.read_scan(frame.path)
        scans.append(np.column_stack([scan.points, scan.intensity]).astype(np.float64))
    inference = InferenceConfig(phase_passes=args.phase_passes)
    base = Relocalizer.from_checkpoint(args.checkpoint, inference=inference)
    print(f"{len(frames)} test frames x {len(yaw_angles_deg(base.preprocess))} turns, "
          f"{args.phase_passes} phase passes")
    print("| ground fit | max m | max deg | median m | pairs > 1 mm | pairs > 0.25 m |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, canonical in (("canonical frame (default)", True), ("sensor frame", False)):
        rectify = replace(base.preprocess.rectify, canonical_yaw=canonical)
        reloc = Relocalizer.from_checkpoint(args.checkpoint, inference=inference,
                                            rectify=rectify)
        change_fa2 = pose_changes(reloc, scans)
        dt = change_fa2[..., 0]
        print(f"| {name} | {dt.max():.2e} | {change_fa2[..., 1].max():.2e} | "
              f"{np.median(dt):.1e} | {(dt > 1e-3).sum()} of {dt.size} | "
              f"{(dt > BOUND_M).sum()} |")


if __name__ == "__main__":
    main()
