"""Evaluation figures: trajectories (ground truth black, prediction red, start a star), error
CDFs, scene-point errors by reliability, by range and as a histogram."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from leader.io import atomic_path

if TYPE_CHECKING:
    from leader.eval.scene import RangeBand


def plot_trajectory(gt_xy: ArrayLike, pred_xy: ArrayLike, path: str | Path, title: str = ""
                    ) -> None:
    """Top view of the ground-truth and predicted positions, written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gt, pred = np.asarray(gt_xy), np.asarray(pred_xy)
    fig, ax = plt.subplots(figsize=(6, 6), dpi=120)
    ax.plot(gt[:, 0], gt[:, 1], "k.", ms=2, label="ground truth")
    ax.plot(pred[:, 0], pred[:, 1], "r.", ms=2, label="prediction")
    if len(gt):
        ax.plot(gt[0, 0], gt[0, 1], "*", ms=14, color="gold", mec="k", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def _figure(title: str, xlabel: str, ylabel: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return plt, fig, ax


def _save(plt, fig, path: str | Path) -> None:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def plot_error_cdf(errors_m: dict[str, ArrayLike], path: str | Path, title: str) -> None:
    """Cumulative distribution of per-frame position errors, one curve per entry (failed
    frames, +inf, keep the curve below 1)."""
    plt, fig, ax = _figure(title, "position error [m]", "fraction of frames")
    for name, errs in errors_m.items():
        e = np.sort(np.asarray(errs, dtype=np.float64))
        if len(e):
            ax.step(e, np.arange(1, len(e) + 1) / len(e), where="post", label=name)
    ax.set_xscale("log")
    ax.set_ylim(0, 1)
    ax.legend(loc="lower right", fontsize=8)
    _save(plt, fig, path)


def error_by_percentile(errors_by_reliability: list[ArrayLike], bins: int = 20
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(bin centres in percent, mean error per bin averaged over frames).

    Each array holds one frame's scene-point errors sorted by DEScending reliability, so
    percentile 0 is the most reliable point.
    """
    per_frame = []
    for errs in errors_by_reliability:
        e = np.asarray(errs, dtype=np.float64)
        if len(e) >= bins:
            per_frame.append([part.mean() for part in np.array_split(e, bins)])
    centres = (np.arange(bins) + 0.5) * 100.0 / bins
    mean = np.mean(per_frame, axis=0) if per_frame else np.full(bins, np.nan)
    return centres, mean


def plot_error_by_reliability(errors_by_reliability: list[ArrayLike], path: str | Path,
                              title: str, bins: int = 20) -> None:
    """Average scene-point error against the reliability percentile (0: most reliable)."""
    centres, mean = error_by_percentile(errors_by_reliability, bins)
    plt, fig, ax = _figure(title, "reliability percentile [%] (0 = most reliable)",
                           "mean scene-point error [m]")
    ax.plot(centres, mean, "o-", ms=3)
    if np.all(mean[np.isfinite(mean)] > 0) and np.isfinite(mean).any():
        ax.set_yscale("log")
    _save(plt, fig, path)


def plot_error_histogram(errors_m: ArrayLike, path: str | Path, title: str, bins: int = 60
                         ) -> None:
    """Histogram of scene-point errors (log-spaced bins: errors span centimetres to 100 m)."""
    e = np.asarray(errors_m, dtype=np.float64)
    e = e[np.isfinite(e)]
    plt, fig, ax = _figure(title, "scene-point error [m]", "points")
    if len(e):
        lo, hi = max(e.min(), 1e-3), max(e.max(), 2e-3)
        ax.hist(np.clip(e, lo, hi), bins=np.geomspace(lo, hi, bins))
        ax.set_xscale("log")
    _save(plt, fig, path)


def plot_error_by_range(bands: Sequence[RangeBand], path: str | Path, title: str) -> None:
    """Median scene-point error of each range band (``leader.eval.scene.RangeBand``), over all
    voxels and over the reliable half; the bar labels give each band's share of the voxels."""
    plt, fig, ax = _figure(title, "horizontal range from the sensor [m]",
                           "median scene-point error [m]")
    labels = [b.label for b in bands]
    x = np.arange(len(bands))
    every = ax.bar(x - 0.2, [b.median_m for b in bands], 0.4, label="all voxels")
    ax.bar(x + 0.2, [b.reliable_median_m for b in bands], 0.4, label="reliable half")
    ax.bar_label(every, labels=[f"{100 * b.share:.0f} %" for b in bands], fontsize=7)
    heights = np.array([[b.median_m, b.reliable_median_m] for b in bands], dtype=np.float64)
    if (heights[np.isfinite(heights)] > 0).any():  # errors span centimetres to 100 m
        ax.set_yscale("log")
    ax.set_xticks(x, labels, fontsize=8)
    ax.legend(loc="upper left", fontsize=8)
    _save(plt, fig, path)
