"""The trajectories of a checked dataset, top view: training runs blue, test runs orange, the
frames named by an error or a warning marked with a red cross."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leader.check.findings import CheckReport, Severity
from leader.io import atomic_path

SPLIT_COLOURS = {"train": "tab:blue", "test": "tab:orange"}


def flagged_timestamps(report: CheckReport, sequence: str) -> np.ndarray:
    """Timestamps named by the errors and warnings of one sequence."""
    ts = [t for f in report.findings if f.sequence == sequence and f.severity != Severity.INFO
          for t in f.frames]
    return np.unique(np.asarray(ts, dtype=np.int64))


def plot_check(report: CheckReport, path: str | Path) -> None:
    """Write the PNG atomically (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7), dpi=120)
    labelled: set[str] = set()
    for name, (ts, xyz) in report.tracks.items():
        split = report.sequences.get(name, "train")
        label = split if split not in labelled else None
        labelled.add(split)
        ax.plot(xyz[:, 0], xyz[:, 1], ".", ms=1.5, color=SPLIT_COLOURS[split], label=label)
        hit = np.isin(ts, flagged_timestamps(report, name))
        if hit.any():
            ax.plot(xyz[hit, 0], xyz[hit, 1], "x", ms=5, color="red",
                    label="flagged" if "flagged" not in labelled else None)
            labelled.add("flagged")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{report.dataset}: {report.root}", fontsize=8)
    if labelled:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
