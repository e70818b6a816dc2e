"""The spread over training seeds behind the bounds of the slow trend test in tests/test_ablate.py.

    python benchmarks/measure_ablation_trends.py --root DATA --out DIR [--seeds 20 21 22]

Runs the quick ablation setting of the test (the stretch of tests/test_convergence.py: frames
44-59 of 2030-01-15 of the `nclt-tiny` world, seed 0, and the test frames along it) once per
training seed: trains Spatial Transformation + TRR, Cartesian + TRR and Spatial Transformation
+ mean Euclidean loss (reusing finished runs in DIR/seed<N>), and prints the numbers the test
compares, one JSON line per seed.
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
    args = parser.parse_args()
    spec = load_spec("synthetic-nclt")
    for seed in args.seeds:
        setting = replace(QUICK, train_sequence=TRAIN_RUN, first=FIRST,
                          train=replace(QUICK.train, seed=seed))
        t0 = time.perf_counter()
        ctx = AblationContext(select_data(spec, args.root, setting), setting,
                              args.out / f"seed{seed}", progress=True)
        trends = measure_trends(ctx)
        print(json.dumps({"seed": seed, "seconds": time.perf_counter() - t0,
                          **trends.as_dict()}), flush=True)


if __name__ == "__main__":
    main()
