"""The PPO trainer behind ``examples/train.py``, importable for other pipelines."""

from torchrl_varcur.trainers.config import ConfigError, validate_config
from torchrl_varcur.trainers.ppo import NonFiniteError, PPOTrainer, library_versions
from torchrl_varcur.trainers.run_dir import is_complete

__all__ = [
    "ConfigError",
    "NonFiniteError",
    "PPOTrainer",
    "is_complete",
    "library_versions",
    "validate_config",
]
