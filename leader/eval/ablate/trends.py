"""The trends the paper reports, measured on one setting (what the slow test asserts).

- Table 3: without the Spatial Transformation the random-yaw error is several times the error
  with it; with it, random yaw changes the error little;
- Table S3: errors grow from the most to the least reliable quartile;
- Table S4 / Table 3: TRR is no worse than the mean Euclidean loss.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from leader.eval.ablate.context import AblationContext

TRENDS_VARIANTS = ("st-trr", "cart-trr", "st-mean")  # training order: the cheapest first


@dataclass(frozen=True)
class Trends:
    """Mean position errors (m) on the test frames, and per reliability quartile."""

    st_normal_m: float
    st_random_yaw_m: float
    cart_normal_m: float
    cart_random_yaw_m: float
    mean_loss_m: float  # ST, mean Euclidean loss, every point to the solver (Table 3 row 4)
    quartile_pose_m: tuple[float, ...]  # most -> least reliable
    quartile_scene_m: tuple[float, ...]  # median scene-coordinate error per quartile
    st_time_ms: float
    cart_time_ms: float

    def as_dict(self) -> dict:
        return asdict(self)


def measure_trends(ctx: AblationContext) -> Trends:
    for variant in TRENDS_VARIANTS:
        ctx.checkpoint(variant)

    def err(variant: str, perturbation: str = "none", ratio: float = 0.5) -> float:
        return ctx.evaluate(variant, perturbation, ratio).metrics.mean_translation_m

    groups = ctx.reliability_groups("st-trr")
    return Trends(err("st-trr"), err("st-trr", "random_yaw"), err("cart-trr"),
                  err("cart-trr", "random_yaw"), err("st-mean", "none", 1.0),
                  tuple(g.metrics.mean_translation_m for g in groups),
                  tuple(g.median_scene_error_m for g in groups),
                  ctx.evaluate("st-trr").time_ms, ctx.evaluate("cart-trr").time_ms)
