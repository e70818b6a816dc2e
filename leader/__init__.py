"""LEADER LiDAR relocalization (CVPR 2026) in plain PyTorch.

Heavy modules (torch, open3d) load lazily so that ``leader --help`` stays fast.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Relocalizer": "leader.relocalizer",
    "Prediction": "leader.relocalizer",
    "ProjectionConfig": "leader.config",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'leader' has no attribute {name!r}")


__all__ = ["Prediction", "ProjectionConfig", "Relocalizer", "__version__"]
