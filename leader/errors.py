"""The exception hierarchy: one type per module, all caught by the CLI as ``LeaderError``."""

from __future__ import annotations


class LeaderError(Exception):
    """Base of every error this library raises on purpose."""


class GeometryError(LeaderError, ValueError):
    """Invalid geometric input (non-finite points, wrong shapes, degenerate planes)."""


class SparseError(LeaderError, ValueError):
    """Invalid sparse tensor input (coordinates, strides, periods, channel counts)."""


class PoseError(LeaderError, ValueError):
    """A pose cannot be estimated from the given correspondences."""


class FormatError(LeaderError, ValueError):
    """A dataset file does not have the expected layout; the message names file and field."""


class ConfigError(LeaderError, ValueError):
    """A configuration value is out of range or inconsistent."""


class CheckpointError(LeaderError, ValueError):
    """A checkpoint file is missing fields or was written by an incompatible version."""


class TrainingError(LeaderError, RuntimeError):
    """Training cannot go on: a non-finite loss or gradient, or a refused resume."""
