"""End to end on generated files: synthetic NCLT-layout data -> training -> relocalization of
held-out frames, against a baseline that ignores the scan, with two controls.

The tiny network trains with the demo recipe, plus 3 moved copies of each scan, on FRAMES
consecutive frames (a ~20 m stretch) of the training run 2030-01-15 of `nclt-tiny` and
relocalizes the frames of the TEST run 2030-07-15 that pass along that stretch (there and back
after its U-turn): another visit of the city (cars moved, another season), the opposite heading
on the way there, lateral offsets of 0.7-1.4 m from the training drive, other sensor noise.
Those frames are never trained on.

Baseline that ignores the scan: every frame gets the training pose closest to the mean
training position. Controls that the bounds must reject: the same pipeline after one epoch,
and the trained model fed one fixed training scan whatever the frame.

Bounds, from a measured spread: see MEASURED below.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from leader.data.learning import prepare_samples, preprocess_config_for, scene_center
from leader.data.sequence import sequence_frames
from leader.data.specs import load_spec
from leader.eval.ablate import QUICK
from leader.eval.evaluate import evaluate
from leader.eval.metrics import PoseMetrics, compute_metrics
from leader.geometry.se3 import pose_error
from leader.relocalizer import Relocalizer
from leader.train import CPU_RECIPE, train

pytestmark = pytest.mark.slow

FRAMES, FIRST = 16, 44  # the test run revisits frames 35-71 of the training run
STEPS = QUICK.train_steps  # 192: why, beside leader.eval.ablate.QUICK
TRAIN_RUN, HELD_OUT_RUN = "2030-01-15", "2030-07-15"
MAX_OFFSET_M = 2.5  # held out: test frames this close to an interior training frame
# Without copies the network fits its 16 scans to 0.05 m but misses the held-out frames by
# 1.15-1.46 m (seeds 20-22, 288 steps); with them, by 0.63-0.69 m (BENCHMARKS.md, "Learning").
AUGMENT = QUICK.augment  # 3 moved copies that keep the recorded heading
SEEDS = (20, 21, 22, 23)  # the test trains with the first; measure_convergence.py runs all
# Measured on the 2-core CPU machine (python benchmarks/measure_convergence.py, 2026-12-18,
# 192 steps, the ground fitted in the canonical frame), on the 28 held-out frames, mean
# position m / mean rotation deg (seeds 24-27, also measured: 0.70-0.97 m, 1.38-2.61 deg):
MEASURED = {  # seed: trained, one-epoch control, fed-a-fixed-scan control
    20: ((0.846, 1.77), (14.00, 123.6), (9.41, 90.0)),
    21: ((0.642, 1.86), (15.27, 130.2), (9.90, 90.1)),
    22: ((1.067, 2.49), (7.34, 111.9), (9.51, 89.7)),
    23: ((1.208, 3.51), (9.59, 115.6), (10.03, 90.0)),
}
MEASURED_BASELINE = (5.00, 89.9)  # the same for every seed
# tools/test.sh runs this on one torch thread (an xdist worker), which sums in another order:
# on the Intel sandbox, 2026-12-21, OMP_NUM_THREADS=1 measure_convergence.py --seeds 20 21 22
# gave 0.821 / 0.727 / 0.964 m, 1.62 / 1.75 / 2.00 deg, controls 8.2-13.9 m (BENCHMARKS.md).
# 1.24x the worst seed's position error (1.5 m is also BASELINE_FRACTION of the baseline) and
# 1.4x its rotation error; the controls are 4x or more beyond the position bound.
MAX_MEAN_M, MAX_MEAN_DEG = 1.5, 5.0
BASELINE_FRACTION = 0.3  # and at most this fraction of the baseline's mean position error


def meets_bounds(m: PoseMetrics, baseline: PoseMetrics) -> bool:
    return (m.failures == 0 and m.mean_translation_m < MAX_MEAN_M
            and m.mean_rotation_deg < MAX_MEAN_DEG
            and m.mean_translation_m < BASELINE_FRACTION * baseline.mean_translation_m)


class _IgnoresInput(Relocalizer):
    """Control: relocalizes every scan as if it were ``fixed`` (the output ignores the input)."""

    def __init__(self, reloc: Relocalizer, fixed: np.ndarray) -> None:
        super().__init__(reloc.model, reloc.scene_center, reloc.preprocess, reloc.inference)
        self.fixed = fixed

    def predict(self, points_xyzi):
        return super().predict(self.fixed)


@dataclass
class SeedRun:
    """Everything one training seed produces: the data, the trained model and the control."""

    spec: object
    train_frames: list
    held_out: list
    trained: Relocalizer
    one_epoch: Relocalizer


def run_seed(root: Path, seed: int, world: int = 0, ground_clearance: float | None = None
             ) -> SeedRun:
    """Generate world ``world`` into ``root`` (once), train STEPS steps and one epoch with
    ``seed``. The test's world 0 trains on frames FIRST..; another world (measure_convergence.py
    --world) on the stretch that ``leader ablate --quick`` would choose there. The test keeps
    every point; measure_convergence.py --ground-clearance measures the demo's ground cut."""
    from leader.eval.ablate.setting import best_stretch_start
    from synth.output.generate import generate, make_config

    data = root / f"data{world}" if world else root / "data"
    generate(make_config("nclt-tiny", world), data, progress=False)
    spec = load_spec("synthetic-nclt")
    pre = preprocess_config_for(spec, ground_clearance=ground_clearance)
    run, test = (sequence_frames(spec, data, name) for name in (TRAIN_RUN, HELD_OUT_RUN))
    first = FIRST if world == 0 else best_stretch_start(run, test, FRAMES, MAX_OFFSET_M)
    train_frames = run[first:first + FRAMES]
    held_out = along_stretch(train_frames, test)
    poses = np.stack([f.pose_44 for f in train_frames])
    center = scene_center(poses, pre.projection.max_range, "mean")
    samples = prepare_samples(train_frames, spec, pre, center, 16, progress=False,
                              augment=AUGMENT)
    cfg = CPU_RECIPE  # the short-run recipe (the demo raises its lr for its longer run)

    def trained(epochs: int) -> Relocalizer:
        run = replace(cfg, epochs=epochs, max_steps=0, seed=seed)
        out = root / f"run{epochs}_{seed}"
        return Relocalizer(train(run, samples, pre, center, out, progress=False).model,
                           center, pre)

    steps_per_epoch = -(-len(samples) // cfg.batch_size)
    return SeedRun(spec, train_frames, held_out, trained(STEPS // steps_per_epoch), trained(1))


def along_stretch(train_frames: list, frames: list) -> list:
    """The ``frames`` within MAX_OFFSET_M of a training frame that is not an end of the stretch
    (the selection of ``leader ablate --quick``)."""
    from leader.eval.ablate.setting import along_stretch as select

    return select(train_frames, frames, MAX_OFFSET_M)


def baseline(train_frames, held_out) -> PoseMetrics:
    """Every held-out frame gets the training pose closest to the mean training position."""
    mean = np.mean([f.pose_44[:3, 3] for f in train_frames], axis=0)
    fixed = min(train_frames, key=lambda f: np.linalg.norm(f.pose_44[:3, 3] - mean)).pose_44
    errors = [pose_error(fixed, f.pose_44) for f in held_out]
    return compute_metrics([e[0] for e in errors], [e[1] for e in errors])


def ignoring_input(run: SeedRun) -> Relocalizer:
    """Control: the trained model fed the first training scan, whatever the frame."""
    first = run.spec.read_scan(run.train_frames[0].path)
    return _IgnoresInput(run.trained, np.column_stack([first.points, first.intensity]))


def held_out_metrics(reloc: Relocalizer, run: SeedRun) -> PoseMetrics:
    return evaluate(reloc, run.spec, run.held_out, progress=False).overall


@pytest.fixture(scope="module")
def setup(convergence_run) -> SeedRun:
    return convergence_run[1]  # run_seed(root, SEEDS[0]), shared with tests/test_ablate.py


def test_trained_network_relocalizes_held_out_frames(setup):
    base = baseline(setup.train_frames, setup.held_out)
    m = held_out_metrics(setup.trained, setup)
    print("held out:", m, "baseline:", base)
    assert m.frames == len(setup.held_out) >= 20
    assert meets_bounds(m, base), (m, base)


def test_controls_fail_the_same_bounds(setup):
    base = baseline(setup.train_frames, setup.held_out)
    early = held_out_metrics(setup.one_epoch, setup)
    assert not meets_bounds(early, base), early
    ignoring = held_out_metrics(ignoring_input(setup), setup)
    assert not meets_bounds(ignoring, base), ignoring


def test_bounds_sit_between_the_measured_seeds_and_controls():
    for trained, *controls in MEASURED.values():
        assert trained[0] < MAX_MEAN_M and trained[1] < MAX_MEAN_DEG
        assert trained[0] < BASELINE_FRACTION * MEASURED_BASELINE[0]
        assert all(c[0] > 2 * MAX_MEAN_M for c in controls)
