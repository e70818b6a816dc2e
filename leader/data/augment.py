"""Training augmentation: each scan seen from a sensor turned and moved a little.

A copy of a scan is the same points expressed in a sensor frame turned by a random yaw (uniform
over the whole circle, continuous) and moved by a small horizontal and vertical offset; its pose
is composed with the same motion, so every point keeps its world coordinate. Copies are drawn
once per (seed, copy, frame) and preprocessed like recorded scans, so the trainer keeps their
neighbour maps too (a fresh draw per step would rebuild them every step, ~1/3 of a CPU step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from leader.errors import ConfigError
from leader.geometry.se3 import invert, make_pose, rot_z, transform

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class AugmentConfig:
    copies: int = 0  # jittered copies per training scan, besides the scan itself
    full_yaw: bool = True  # yaw uniform over [0, 2 pi)
    xy_sigma_m: float = 0.5  # std of the horizontal sensor offset
    z_sigma_m: float = 0.1  # std of the sensor height offset
    seed: int = 0

    def __post_init__(self) -> None:
        if self.copies < 0 or self.xy_sigma_m < 0 or self.z_sigma_m < 0:
            raise ConfigError("augment: copies and sigmas must be >= 0, got "
                              f"{self.copies}, {self.xy_sigma_m}, {self.z_sigma_m}")


NO_AUGMENT = AugmentConfig()


def draw_motion(config: AugmentConfig, copy: int, timestamp: int) -> F64:
    """The sensor motion A_44 of one copy; reproducible from (seed, copy, timestamp)."""
    rng = np.random.default_rng([config.seed, copy, timestamp % 2**63])
    yaw = rng.uniform(0.0, 2 * np.pi) if config.full_yaw else 0.0
    d_3 = np.array([*rng.normal(0.0, config.xy_sigma_m, 2), rng.normal(0.0, config.z_sigma_m)])
    return make_pose(rot_z(yaw), d_3)


def move_sensor(points_xyzi_n4: NDArray, pose_44: F64, motion_44: F64
                ) -> tuple[F64, F64]:
    """The scan and pose seen from the sensor moved by ``motion_44`` (world points unchanged)."""
    out = np.array(points_xyzi_n4, dtype=np.float64)
    out[:, :3] = transform(invert(motion_44), out[:, :3])
    return out, np.asarray(pose_44, dtype=np.float64) @ motion_44
