"""The PPO trainer behind ``examples/train.py``, importable for other pipelines."""

from torchrl_varcur.trainers.config import ConfigError, validate_config
from torchrl_varcur.trainers.ppo import NonFiniteError, PPOTrainer, is_complete, library_versions

__all__ = [
    "ConfigError",
    "NonFiniteError",
    "PPOTrainer",
    "is_complete",
    "library_versions",
    "validate_config",
]
