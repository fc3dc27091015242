"""NavNet network: config, blocks, the recurrent network and its step state, the closed-loop policy and its
test-time settings, checkpoints."""

from examples.common.integrity import CheckpointError

from .actor import HistoryActor, LinearActor, action_history, center_values, value_history
from .checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    load_checkpoint,
    load_model,
    save_checkpoint,
    train_config_of,
)
from .config import MAX_HISTORY, NavNetConfig, config_for_task, scale_widths
from .encoders import ConeEncoder, ImageEncoder, MapEncoder, RewardModel, images_to_float
from .navnet import NavNet
from .policy import NavNetPolicy, OccupancyState
from .state import NavNetState, StepEvidence
from .test_time import TestTimeSettings

__all__ = [
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
    "MAX_HISTORY",
    "CheckpointError",
    "ConeEncoder",
    "HistoryActor",
    "ImageEncoder",
    "LinearActor",
    "MapEncoder",
    "NavNet",
    "NavNetConfig",
    "NavNetPolicy",
    "NavNetState",
    "OccupancyState",
    "RewardModel",
    "StepEvidence",
    "TestTimeSettings",
    "action_history",
    "center_values",
    "config_for_task",
    "images_to_float",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "scale_widths",
    "train_config_of",
    "value_history",
]
