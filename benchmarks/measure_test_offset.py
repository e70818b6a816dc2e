"""Relocalization error against how far the test drive is from the training data: in space
(its lateral shift) and in time (the season of the city it sees).

    PYTHONPATH=. python benchmarks/measure_test_offset.py --out DIR --world 0 \
        --variants 1.0 0.5 0.0 1.0@0 0.0@0

`nclt-tiny` drives its test run 1.0 m beside its lane (the Segway preset's `lateral_shift_m`),
so its test frames lie ~1 m from the nearest training frame (0.26-0.27 m in the real NCLT
split, BENCHMARKS.md "Dataset check"), and on a later visit of the city (moved cars, trees
regrown or stripped, a construction site). A variant ``SHIFT`` drives the test run SHIFT m
beside the lane; ``SHIFT@S`` also shows it the city of visit S (0: the first training run's).
Each variant is generated as a world of its own; the training runs and their frames are the
same in all of them (checked here), so the demo's recipe (`leader.demo.DemoConfig`, no time
budget: every machine trains the same steps) is trained once, on the first variant, and that
one checkpoint is evaluated on every variant's test run and on the training frames themselves.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from leader.data.sequence import split_frames
from leader.demo import DemoConfig, demo_preprocess, train_demo_model
from leader.eval.workflow import EvalConfig, evaluate_checkpoint
from synth.motion.runs import distance_to_training
from synth.output.generate import generate, make_config
from synth.output.presets import DatasetPreset, dataset_preset


@dataclass(frozen=True)
class TestSeasonPreset(DatasetPreset):
    """A preset whose test runs see the city of visit ``test_season`` (None: their own)."""

    test_season: int | None = None

    def season_indices(self) -> tuple[int, ...]:
        own = super().season_indices()
        if self.test_season is None:
            return own
        return own[: len(self.train)] + (self.test_season,) * len(self.test)


def parse_variant(text: str) -> tuple[float, int | None]:
    shift, _, season = text.partition("@")
    return float(shift), (int(season) if season else None)


def generate_variant(world: int, shift_m: float, season: int | None, root: Path,
                     frame_rate_hz: float):
    """The demo's world with the test run moved as asked; its dataset spec."""
    base = dataset_preset("nclt-tiny")
    if frame_rate_hz != base.frame_rate_hz:
        base = replace(base, frame_rate_hz=frame_rate_hz)
    preset = base if season is None else TestSeasonPreset(
        **{f.name: getattr(base, f.name) for f in fields(base)}, test_season=season)
    preset = replace(preset, runs={**base.runs, "test_shift_m": shift_m})
    cfg = make_config(preset, world)
    generate(cfg, root, progress=False)
    return cfg.preset.load_spec()


def training_poses(spec, root: Path) -> np.ndarray:
    return np.array([f.pose_44 for f in split_frames(spec, root, "train")])


def evaluate_row(checkpoint: Path, spec, root: Path, split: str, out: Path, demo: DemoConfig,
                 every: int, **extra: object) -> dict:
    """The demo's error measures of ``checkpoint`` on one split of ``root``."""
    report = evaluate_checkpoint(checkpoint, spec, root, out,
                                 EvalConfig(split=split, every=every,
                                            phase_passes=demo.phase_passes), progress=False)
    m = report.overall
    return {**extra, "split": split, "mean_m": m.mean_translation_m,
            "median_m": m.median_translation_m, "mean_deg": m.mean_rotation_deg,
            "within_0.5": m.within_m["0.5"], "residual_m": report.median_selected_residual_m,
            "frames": m.frames}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--world", type=int, default=0, help="the world's generator seed")
    ap.add_argument("--variants", nargs="+", default=["1.0", "0.5", "0.0", "1.0@0", "0.0@0"],
                    help="SHIFT or SHIFT@SEASON; the first is trained on")
    ap.add_argument("--frame-rate", type=float, default=1.0,
                    help="frames per second of every run (the preset's: 1); the test runs are "
                         "evaluated on their frames of the 1 Hz grid")
    ap.add_argument("--copies", type=int, default=None,
                    help="moved copies per training scan (default: the demo's)")
    ap.add_argument("--max-steps", type=int, default=0, help="0: the demo's (a smoke run: 8)")
    args = ap.parse_args()
    if args.frame_rate < 1 or args.frame_rate != round(args.frame_rate):
        raise SystemExit(f"--frame-rate: expected a whole number of Hz >= 1, got "
                         f"{args.frame_rate}")
    demo = DemoConfig(seed=args.world, time_budget_s=0.0)
    if args.copies is not None:
        demo = replace(demo, augment=replace(demo.augment, copies=args.copies))
    if args.max_steps:
        demo = replace(demo, train=replace(demo.train, max_steps=args.max_steps))
    every_test = round(args.frame_rate)  # frames k * every_test lie on the 1 Hz grid
    tag = "" if args.frame_rate == 1.0 else f"-{args.frame_rate:g}hz"

    # One world per variant: every variant must hold the very same training frames.
    variants = [parse_variant(v) for v in args.variants]
    roots = {v: args.out / f"world{args.world}{tag}-shift{v[0]:g}-season{v[1]}" for v in variants}
    specs = {v: generate_variant(args.world, *v, roots[v], args.frame_rate) for v in variants}
    first = variants[0]
    train_44 = training_poses(specs[first], roots[first])
    for v in variants[1:]:
        if not np.array_equal(training_poses(specs[v], roots[v]), train_44):
            raise SystemExit(f"variant {v}: the training frames differ from {first}'s")

    # Train the demo's recipe once, on the first variant.
    spec, root = specs[first], roots[first]
    run = f"train{args.world}{tag}" + ("" if args.copies is None else f"-copies{args.copies}")
    result = train_demo_model(demo, spec, root, args.out / run, demo_preprocess(demo, spec),
                              progress=False).result

    rows = []
    for v in variants:
        test_xy = np.array([f.pose_44[:2, 3] for f in
                            split_frames(specs[v], roots[v], "test", every_test)])
        dist_n = distance_to_training(test_xy, train_44[:, :2, 3])
        rows.append(evaluate_row(result.checkpoint, specs[v], roots[v], "test",
                                 args.out / f"{roots[v].name}-{run}-eval", demo, every_test,
                                 shift_m=v[0], season=v[1],
                                 median_distance_m=float(np.median(dist_n))))
    # The limit of distance 0: the recorded training frames themselves.
    rows.append(evaluate_row(result.checkpoint, spec, root, "train",
                             args.out / f"{root.name}-{run}-train-eval", demo, 1,
                             shift_m=None, season=None, median_distance_m=0.0))
    print(f"world {args.world}, {args.frame_rate:g} Hz, {demo.augment.copies} moved copies "
          f"per training scan, {len(train_44)} training frames, {result.steps} steps")
    print("| frames | median distance to training m | mean m | median m | mean deg "
          "| < 0.5 m | selected-half residual m |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {label(r)} | {r['median_distance_m']:.2f} | {r['mean_m']:.3f} | "
              f"{r['median_m']:.3f} | {r['mean_deg']:.2f} | {100 * r['within_0.5']:.1f} % | "
              f"{r['residual_m']:.2f} |")
    (args.out / f"offset-{run}.json").write_text(json.dumps(rows, indent=2))


def label(row: dict) -> str:
    if row["shift_m"] is None:
        return "training frames"
    season = "its own visit" if row["season"] is None else f"visit {row['season']}'s city"
    return f"test run {row['shift_m']:g} m beside the lane, {season}"


if __name__ == "__main__":
    main()
