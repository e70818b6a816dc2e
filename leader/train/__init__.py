"""Training: the loop, resumable state and the resolved configuration next to the results."""

from leader.train.trainer import CPU_RECIPE, TrainConfig, TrainResult, train

__all__ = ["CPU_RECIPE", "TrainConfig", "TrainResult", "train"]
