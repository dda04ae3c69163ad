"""The trainer behind ``examples/train.py``, importable for other pipelines: one loop for one
seed or a pack of seeds (``VarianceTrainer``)."""

from torchrl_varcur.errors import ConfigError, NonFiniteError
from torchrl_varcur.records.run_dir import is_complete
from torchrl_varcur.trainers.components import library_versions
from torchrl_varcur.trainers.config import validate_config
from torchrl_varcur.trainers.schema import TrainConfig, register_configs
from torchrl_varcur.trainers.trainer import PackedPPOTrainer, PPOTrainer, VarianceTrainer

__all__ = [
    "ConfigError",
    "NonFiniteError",
    "PPOTrainer",
    "PackedPPOTrainer",
    "TrainConfig",
    "VarianceTrainer",
    "is_complete",
    "library_versions",
    "register_configs",
    "validate_config",
]
