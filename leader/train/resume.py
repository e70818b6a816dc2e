"""Refuse to resume a run folder with a configuration other than the one it was started with."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from leader.errors import TrainingError


def differences(saved: Any, now: Any, prefix: str = "") -> list[str]:
    """``field: saved X, now Y`` for every leaf that differs between two nested dicts."""
    if isinstance(saved, dict) and isinstance(now, dict):
        out = []
        for key in sorted(set(saved) | set(now)):
            out += differences(saved.get(key, "<absent>"), now.get(key, "<absent>"),
                               f"{prefix}{key}.")
        return out
    if _normal(saved) == _normal(now):
        return []
    return [f"{prefix.rstrip('.')}: saved {saved!r}, now {now!r}"]


def _normal(value: Any) -> Any:
    return json.loads(json.dumps(value))  # tuples and lists compare equal, as in the file


def check_resume(path: Path, now: dict[str, Any], ignore: set[str], force: bool,
                 defaults: dict[str, Any] | None = None) -> None:
    """Compare ``now`` with the JSON saved at ``path`` (fields in ``ignore`` may change).

    Top-level fields the saved file lacks (added to the config since) count as ``defaults``.
    """
    if not path.is_file():
        return
    saved = _merge(defaults or {}, json.loads(path.read_text()))
    diffs = [d for d in differences(saved, now) if not _ignored(d.split(":")[0], ignore)]
    if diffs and not force:
        raise TrainingError(f"{path.parent}: resuming with a configuration other than the "
                            "saved one (" + "; ".join(diffs) + "); use another folder, or "
                            "--force to go on with the new one")


def _ignored(name: str, ignore: set[str]) -> bool:
    return any(name == i or name.startswith(f"{i}.") for i in ignore)


def _merge(defaults: dict[str, Any], saved: dict[str, Any]) -> dict[str, Any]:
    """``saved`` with the fields it lacks taken from ``defaults`` (nested)."""
    out = dict(defaults)
    for key, value in saved.items():
        base = out.get(key)
        out[key] = (_merge(base, value) if isinstance(base, dict) and isinstance(value, dict)
                    else value)
    return out
