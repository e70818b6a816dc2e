"""The spread over training seeds that sets the bounds of tests/test_convergence.py.

    python benchmarks/measure_convergence.py [--seeds 20 21 22] [--world W] [--ground-clearance M]

Runs the test's own pipeline (same data, steps, recipe) once per seed and prints, per seed, the
held-out metrics of the trained model, of the one-epoch control and of the input-ignoring
control, next to the scan-ignoring baseline. Copy the numbers into the test's MEASURED.
``--world W`` runs the same on world W of ``nclt-tiny`` (the test's is 0), on the 16-frame stretch
that ``leader ablate --quick`` chooses there: do the bounds hold on worlds they were not set on?
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from test_convergence import (
    SEEDS,
    baseline,
    held_out_metrics,
    ignoring_input,
    meets_bounds,
    run_seed,
)


def _row(name: str, m) -> str:
    return (f"| {name} | {m.mean_translation_m:.3f} | {m.median_translation_m:.3f} | "
            f"{m.mean_rotation_deg:.2f} | {m.failures} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    parser.add_argument("--world", type=int, default=0, help="nclt-tiny world seed")
    parser.add_argument("--ground-clearance", type=float, default=None,
                        help="drop the points this many m above the ground (the demo's cut; "
                             "the test keeps every point)")
    args = parser.parse_args()
    print("| seed / model | mean m | median m | mean deg | failures | meets bounds |")
    print("| --- | ---: | ---: | ---: | ---: | :---: |")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            t0 = time.perf_counter()
            run = run_seed(Path(tmp), seed, args.world, args.ground_clearance)
            base = baseline(run.train_frames, run.held_out)
            print(f"world {args.world}: {len(run.held_out)} held-out frames", flush=True)
            models = {"trained": run.trained, "one epoch": run.one_epoch,
                      "ignores input": ignoring_input(run)}
            for name, reloc in models.items():
                m = held_out_metrics(reloc, run)
                print(f"{_row(f'{seed} {name}', m)} {'yes' if meets_bounds(m, base) else 'no'} |")
            print(f"{_row(f'{seed} baseline', base)} - |  ({time.perf_counter() - t0:.0f} s)",
                  flush=True)


if __name__ == "__main__":
    main()
