"""The spread over training seeds behind the bounds of the slow trend test in tests/test_ablate.py.

    python benchmarks/measure_ablation_trends.py --root DATA --out DIR [--seeds 20 21 22]

Runs the quick ablation setting of the test (the stretch of tests/test_convergence.py: frames
44-59 of 2030-01-15 of the `nclt-tiny` world, seed 0, and the test frames along it) once per
training seed: trains Spatial Transformation + TRR, Cartesian + TRR and Spatial Transformation
+ mean Euclidean loss (reusing finished runs in DIR/seed<N>), and prints the numbers the test
compares, one JSON line per seed.

``--losses-only`` trains only the two Spatial Transformation models and prints the 2 x 2 of
Table 3's TRR rows: each loss's model with the reliable half (TRR at test) and with every point
(``--steps N`` trains N steps instead of the quick setting's 192).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from leader.data.specs import load_spec
from leader.eval.ablate import QUICK
from leader.eval.ablate.context import AblationContext
from leader.eval.ablate.setting import select_data
from leader.eval.ablate.trends import measure_trends

TRAIN_RUN, FIRST = "2030-01-15", 44  # tests/test_convergence.py


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="nclt-tiny, seed 0")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[20, 21, 22])
    parser.add_argument("--steps", type=int, default=QUICK.train_steps)
    parser.add_argument("--losses-only", action="store_true",
                        help="only ST + TRR and ST + mean loss, each with half / all points")
    args = parser.parse_args()
    spec = load_spec("synthetic-nclt")
    for seed in args.seeds:
        setting = replace(QUICK, train_sequence=TRAIN_RUN, first=FIRST, train_steps=args.steps,
                          train=replace(QUICK.train, seed=seed))
        t0 = time.perf_counter()
        ctx = AblationContext(select_data(spec, args.root, setting), setting,
                              args.out / f"seed{seed}", progress=True)
        numbers = loss_rows(ctx) if args.losses_only else measure_trends(ctx).as_dict()
        print(json.dumps({"seed": seed, "steps": args.steps,
                          "seconds": time.perf_counter() - t0, **numbers}), flush=True)


def loss_rows(ctx: AblationContext) -> dict[str, float]:
    """Mean position error (m) of ST + TRR and ST + mean loss, reliable half and all points."""
    return {f"{variant}_select{ratio:g}_m":
            ctx.evaluate(variant, "none", ratio).metrics.mean_translation_m
            for variant in ("st-trr", "st-mean") for ratio in (0.5, 1.0)}


if __name__ == "__main__":
    main()
