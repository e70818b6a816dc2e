"""Model checkpoints: network config, preprocessing config, scene frame and weights.

The scene centre is the float64 offset subtracted from every training target (public code:
mean x, mean y, min z of the training poses, shifted down by twice the maximum range); it is
stored as a list of Python floats, never as a float32 tensor, so UTM-sized offsets survive.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from leader.config import from_dict, to_dict
from leader.errors import CheckpointError
from leader.io import atomic_path
from leader.model.network import LeaderNet, NetworkConfig
from leader.preprocess import PreprocessConfig

FORMAT = "leader-checkpoint"
VERSION = 1


@dataclass
class Checkpoint:
    """Everything needed to rebuild a trained model and use it for inference."""

    network: NetworkConfig
    preprocess: PreprocessConfig
    scene_center: np.ndarray  # (3,) float64
    state_dict: dict[str, torch.Tensor]
    extra: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None  # the file it was read from (named in errors)

    def build_model(self, device: torch.device | str = "cpu") -> LeaderNet:
        """The network with the saved weights; CheckpointError when they do not fit it."""
        model = LeaderNet(self.network)
        try:
            model.load_state_dict(self.state_dict)
        except RuntimeError as err:  # torch reports shape and key mismatches this way
            lines = [ln.strip() for ln in str(err).splitlines()[1:] if ln.strip()]
            more = f" (and {len(lines) - 2} more)" if len(lines) > 2 else ""
            raise CheckpointError(f"{self.path or '<checkpoint>'}: field 'state_dict': expected "
                                  f"weights of the saved network config, got "
                                  f"{'; '.join(lines[:2])}{more}") from err
        return model.to(device).eval()


def save_checkpoint(path: str | os.PathLike[str], model: LeaderNet,
                    preprocess: PreprocessConfig, scene_center: Any,
                    extra: dict[str, Any] | None = None) -> None:
    """Write a checkpoint atomically (temporary file, then rename)."""
    center = np.asarray(scene_center, dtype=np.float64).reshape(3)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "network": to_dict(model.config),
        "preprocess": to_dict(preprocess),
        "scene_center": [float(c) for c in center],
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "extra": extra or {},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Read and validate a checkpoint written by :func:`save_checkpoint`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a corrupt file
        raise CheckpointError(f"{path}: not a readable checkpoint ({err})") from err
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path}: field 'format': expected {FORMAT!r}")
    if payload.get("version") != VERSION:
        raise CheckpointError(f"{path}: field 'version': expected {VERSION}, got "
                              f"{payload.get('version')!r}")
    for key in ("network", "preprocess", "scene_center", "state_dict"):
        if key not in payload:
            raise CheckpointError(f"{path}: missing field {key!r}")
    return Checkpoint(
        network=from_dict(NetworkConfig, payload["network"]),
        preprocess=from_dict(PreprocessConfig, payload["preprocess"]),
        scene_center=np.asarray(payload["scene_center"], dtype=np.float64),
        state_dict=payload["state_dict"],
        extra=payload.get("extra", {}),
        path=path,
    )
