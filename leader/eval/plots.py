"""Trajectory plots: ground truth black, prediction red, start marked by a star."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from leader.io import atomic_path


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
