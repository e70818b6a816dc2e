"""Datasets: file formats read AND written (``leader.data.formats``) and declarative specs
(``leader.data.specs``, reading ``datasets/*.toml``).

``load_spec`` and ``DatasetSpec`` load lazily, so importing one format module stays cheap.
"""

from __future__ import annotations

from typing import Any

_LAZY = {"DatasetSpec": "leader.data.specs", "load_spec": "leader.data.specs"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'leader.data' has no attribute {name!r}")


__all__ = ["DatasetSpec", "load_spec"]
