"""Training scalars: ``RUN/metrics.csv`` (one row per step, one per validation) and TensorBoard.

Step rows carry (step, epoch, loss, lr, seconds, grad_norm: the global gradient norm before
any clipping); validation rows carry the epoch's validation metrics at the step they were
taken. A resumed run first drops the rows after the restored step (written by the interrupted
run after its last save), so the file matches the state.
TensorBoard event files are written under ``RUN/tensorboard`` when the package is installed.
"""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

from leader.io import atomic_write_text

METRICS_FILE = "metrics.csv"
STEP_FIELDS = ("step", "epoch", "loss", "lr", "seconds", "grad_norm")
VAL_FIELDS = ("val_loss", "val_error_m", "val_within_1m", "val_scans")
COLUMNS = ("kind", *STEP_FIELDS, *VAL_FIELDS)


class MetricsLog:
    """Appends rows to the CSV (and TensorBoard); only the main process makes one."""

    def __init__(self, out: Path, resume_step: int) -> None:
        self.path = out / METRICS_FILE
        self._keep_until(resume_step)
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 - closed by close()
        self._csv = csv.DictWriter(self._file, COLUMNS, restval="")
        if self._file.tell() == 0:
            self._csv.writeheader()
        self._tb = _tensorboard(out / "tensorboard")

    def _keep_until(self, step: int) -> None:
        if not self.path.is_file():
            return
        with open(self.path, newline="") as handle:
            rows = [r for r in csv.DictReader(handle) if int(r["step"]) <= step]
        lines = [",".join(COLUMNS)] + [",".join(r.get(c, "") or "" for c in COLUMNS)
                                       for r in rows]
        atomic_write_text(self.path, "\n".join(lines) + "\n")

    def step(self, step: int, epoch: int, loss: float, lr: float, seconds: float,
             grad_norm: float) -> None:
        self._csv.writerow({"kind": "step", "step": step, "epoch": epoch, "loss": f"{loss:.6g}",
                            "lr": f"{lr:.6g}", "seconds": f"{seconds:.4f}",
                            "grad_norm": f"{grad_norm:.6g}"})
        self._file.flush()
        if self._tb is not None:
            self._tb.add_scalar("train/loss", loss, step)
            self._tb.add_scalar("train/lr", lr, step)
            self._tb.add_scalar("train/grad_norm", grad_norm, step)

    def validation(self, step: int, epoch: int, metrics: dict[str, float]) -> None:
        self._csv.writerow({"kind": "val", "step": step, "epoch": epoch}
                           | {k: f"{v:.6g}" for k, v in metrics.items()})
        self._file.flush()
        if self._tb is not None:
            for k, v in metrics.items():
                self._tb.add_scalar(f"val/{k.removeprefix('val_')}", v, step)

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def _tensorboard(folder: Path):
    if importlib.util.find_spec("tensorboard") is None:
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(folder))


def read_metrics(path: Path) -> list[dict[str, str]]:
    """The rows of a ``metrics.csv``."""
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))
