"""Training: the loop, resumable state and the resolved configuration next to the results."""

from leader.train.trainer import TrainConfig, TrainResult, train

__all__ = ["TrainConfig", "TrainResult", "train"]
