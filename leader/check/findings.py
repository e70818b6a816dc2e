"""What ``leader check`` reports: typed findings with a severity, and the report over them."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

from leader.io import atomic_write_text

#: Flagged frames kept per finding (the count is always complete).
MAX_FRAMES_LISTED = 1000


class Severity(str, Enum):
    """ERROR makes the check fail (exit 1); WARNING is listed, not fatal; INFO is a statistic."""

    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass(frozen=True)
class Finding:
    """One fact about the dataset: which check, how bad, where, what, and how many frames."""

    check: str
    severity: Severity
    message: str
    sequence: str = ""  # "" for the dataset as a whole
    path: str = ""
    count: int = 1
    frames: tuple[int, ...] = ()  # timestamps of the frames concerned (at most MAX_FRAMES_LISTED)
    values: dict[str, float] = field(default_factory=dict)  # statistics, machine-readable


def finding(check: str, severity: Severity, message: str, *, sequence: str = "",
            path: str | Path = "", frames: Any = (), count: int | None = None,
            values: dict[str, float] | None = None) -> Finding:
    """A :class:`Finding` whose ``count`` defaults to the number of frames (1 when none)."""
    listed = tuple(int(t) for t in list(frames)[:MAX_FRAMES_LISTED])
    n = count if count is not None else max(len(frames), 1)
    return Finding(check, severity, message, sequence, str(path), n, listed, values or {})


@dataclass
class CheckReport:
    """Every finding of a run, plus what was checked."""

    root: str
    dataset: str
    sequences: dict[str, str]  # name -> split ("train" | "test")
    findings: list[Finding]
    deep: bool = False
    # (timestamps, xyz) of every sequence's finite poses: for the plot, not for the JSON
    tracks: dict[str, tuple[Any, Any]] = field(default_factory=dict, repr=False)

    def of(self, severity: Severity) -> list[Finding]:
        return [f for f in self.findings if f.severity == severity]

    @property
    def ok(self) -> bool:
        """True when no finding is an error."""
        return not self.of(Severity.ERROR)

    def as_dict(self) -> dict[str, Any]:
        counts = {s.value: len(self.of(s)) for s in Severity}
        return {"root": self.root, "dataset": self.dataset, "deep": self.deep,
                "sequences": self.sequences, "ok": self.ok, "counts": counts,
                "findings": [_plain(asdict(f)) for f in self.findings]}

    def write_json(self, path: str | Path) -> None:
        atomic_write_text(path, json.dumps(self.as_dict(), indent=2) + "\n")


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """asdict output with the enum as its value and tuples as lists (JSON)."""
    return {k: (v.value if isinstance(v, Severity) else list(v) if isinstance(v, tuple) else v)
            for k, v in d.items()}
