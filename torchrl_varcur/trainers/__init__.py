"""The PPO trainer behind ``examples/train.py``, importable for other pipelines."""

from torchrl_varcur.records.run_dir import is_complete
from torchrl_varcur.trainers.config import ConfigError, validate_config
from torchrl_varcur.trainers.ppo import NonFiniteError, PPOTrainer, library_versions
from torchrl_varcur.trainers.schema import TrainConfig, register_configs

__all__ = [
    "ConfigError",
    "NonFiniteError",
    "PPOTrainer",
    "TrainConfig",
    "is_complete",
    "library_versions",
    "register_configs",
    "validate_config",
]
