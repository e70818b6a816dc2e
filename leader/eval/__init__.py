"""Evaluation: per-frame relocalization, pose-error metrics, trajectory plots."""

from leader.eval.evaluate import EvalReport, FrameResult, evaluate
from leader.eval.metrics import PoseMetrics, compute_metrics

__all__ = ["EvalReport", "FrameResult", "PoseMetrics", "compute_metrics", "evaluate"]
