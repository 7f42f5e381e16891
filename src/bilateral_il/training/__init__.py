"""training: the autoregressive-number trainer, run folders with checkpoints and resume, Optuna tuning."""

from .runs import RunError, layer_configs, train_layer
from .trainer import TrainConfig, train

__all__ = ["RunError", "TrainConfig", "layer_configs", "train", "train_layer"]
