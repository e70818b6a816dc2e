"""The registered studies: each names the variants it trains and builds one table.

table3 (main paper Table 3): Spatial Transformation x TRR in training x TRR at test, on
normal and randomly yaw-turned scans, with inference time and parameters. s4: the three
losses. table5: test-time perturbations. s1: fixed yaw turns, with and without the Spatial
Transformation. s3: the pose from each reliability quartile alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from leader.eval.ablate.context import AblationContext, EvalRecord
from leader.eval.ablate.tables import Table, mark, pair
from leader.eval.ablate.variants import VARIANTS
from leader.eval.perturb import PERTURBATIONS, yaw_perturbation
from leader.loss import get_loss
from leader.pose import RELIABLE_RATIO

ALL_POINTS = 1.0  # select_ratio of "TRR at test off": the solver gets every point


def _cell(r: EvalRecord) -> str:
    return pair(r.metrics.mean_translation_m, r.metrics.mean_rotation_deg)


def _values(r: EvalRecord, **extra) -> dict:
    return extra | {"metrics": r.metrics.as_dict(), "time_ms": r.time_ms,
                    "parameters": r.parameters, "rectifier": r.rectifier}


# Table 3 rows: method, variant (grid + training loss), TRR at test.
TABLE3_ROWS = ((1, "cart-mean", False), (2, "cart-trr", False), (3, "cart-trr", True),
               (4, "st-mean", False), (5, "st-trr", False), (6, "st-trr", True))


def table3(ctx: AblationContext) -> Table:
    t = Table("table3", "Table 3: Spatial Transformation and TRR (mean position, orientation "
              "error m, deg)", ["Method", "ST", "TRR-Train", "TRR-Test", "Normal Point Cloud",
                                "Yaw-Perturbed Point Cloud", "Inference Time (ms)",
                                "Parameters"])
    for method, variant, trr_test in TABLE3_ROWS:
        ratio = RELIABLE_RATIO if trr_test else ALL_POINTS
        normal = ctx.evaluate(variant, "none", ratio)
        turned = ctx.evaluate(variant, "random_yaw", ratio)
        t.add([str(method), mark(variant.startswith("st")), mark(variant.endswith("trr")),
               mark(trr_test), _cell(normal), _cell(turned), f"{normal.time_ms:.0f}",
               f"{normal.parameters / 1e6:.3f} M"],
              {"method": method, "variant": variant, "select_ratio": ratio,
               "normal": _values(normal), "yaw_perturbed": _values(turned)})
    t.notes = ["ST off: Cartesian voxels of the same size, non-cyclic encoder of the same "
               "widths. TRR-Train off: mean Euclidean loss. TRR-Test off: the solver gets "
               "every point instead of the reliable half. Yaw-perturbed: each scan turned by "
               "a random yaw (seeded per frame)."]
    return t


def s4(ctx: AblationContext) -> Table:
    t = Table("s4", "Table S4: loss functions (mean position, orientation error m, deg)",
              ["Method", "Error (m, deg)"])
    for label, variant in (("Mean Euclidean loss", "st-mean"), ("Matching loss", "st-matching"),
                           ("TRR loss (Ours)", "st-trr")):
        ratio = get_loss(VARIANTS[variant].loss).test_select_ratio
        r = ctx.evaluate(variant, "none", ratio)
        t.add([label, _cell(r)], _values(r, variant=variant, select_ratio=ratio))
    t.notes = ["The mean Euclidean loss trains no reliability, so its solver gets every point "
               "(Table 3, method 4); matching selects by its learnt sigma, TRR by u."]
    return t


# (perturbation, levelled at test, label suffix). The paper's pitch/roll row tests
# the tolerance "without relying on ground point correction": its scans are not levelled at
# test. The last two rows separate the two effects: what turning the correction off costs by
# itself, and what levelling gives back.
UNLEVELLED = ", no ground correction"
TABLE5_ROWS = (("none", True, ""), ("fov180", True, ""), ("dropout", True, ""),
               ("noise", True, ""), ("pitch_roll", False, UNLEVELLED), ("yaw180", True, ""),
               ("random_yaw", True, ""), ("none", False, UNLEVELLED),
               ("pitch_roll", True, ", ground-levelled"))


def table5(ctx: AblationContext) -> Table:
    t = Table("table5", "Table 5: robustness to degraded scans (mean position, orientation "
              "error m, deg)", ["Test Condition", "Error (m, deg)"])
    for name, levelled, suffix in TABLE5_ROWS:
        r = ctx.evaluate("st-trr", name, level=levelled)
        t.add([PERTURBATIONS[name].label + suffix, _cell(r)], _values(r, perturbation=name))
    t.notes = ["LEADER (Spatial Transformation, TRR in training and at test), trained on "
               "ground-levelled scans. No ground correction: at test the scans are not "
               "levelled (only the ground's height is corrected), so a pitch or roll reaches "
               "the network; ground-levelled: the preprocessing's rectification levels it."]
    return t


S1_ANGLES_DEG = (90.0, 180.0, 270.0, 1.0, 2.8125, 33.3)


def s1(ctx: AblationContext) -> Table:
    t = Table("s1", "Table S1: fixed yaw turns (mean position, orientation error m, deg)",
              ["Yaw Angle", "LEADER", "w/o ST"])
    rows = [("Original", PERTURBATIONS["none"])]
    rows += [(yaw_perturbation(a).label, yaw_perturbation(a))
             for a in S1_ANGLES_DEG[:3]]
    rows += [("Random Yaw", PERTURBATIONS["random_yaw"])]
    rows += [(yaw_perturbation(a).label + " (off grid)", yaw_perturbation(a))
             for a in S1_ANGLES_DEG[3:]]
    for label, pert in rows:
        st, cart = ctx.evaluate("st-trr", pert), ctx.evaluate("cart-trr", pert)
        t.add([label, _cell(st), _cell(cart)],
              {"perturbation": pert.name, "leader": _values(st), "without_st": _values(cart)})
    t.notes = ["w/o ST: Cartesian voxels and a non-cyclic encoder, TRR in training and at "
               "test. Off-grid turns are not multiples of the 5.625 deg encoder stride."]
    return t


def s3(ctx: AblationContext) -> Table:
    t = Table("s3", "Table S3: pose from each reliability quartile alone",
              ["Reliability Quartile", "Error (m/deg)", "Median scene-coordinate error (m)"])
    for g in ctx.reliability_groups("st-trr", 4):
        m = g.metrics
        t.add([g.label, pair(m.mean_translation_m, m.mean_rotation_deg),
               f"{g.median_scene_error_m:.2f}"], g.as_dict())
    t.notes = ["LEADER; the correspondences of each scan split by descending reliability u."]
    return t


@dataclass(frozen=True)
class Study:
    name: str
    variants: tuple[str, ...]  # trained before the study runs
    build: Callable[[AblationContext], Table]


STUDIES: dict[str, Study] = {s.name: s for s in (
    Study("table3", ("cart-mean", "cart-trr", "st-mean", "st-trr"), table3),
    Study("s4", ("st-mean", "st-matching", "st-trr"), s4),
    Study("table5", ("st-trr",), table5),
    Study("s1", ("st-trr", "cart-trr"), s1),
    Study("s3", ("st-trr",), s3),
)}
