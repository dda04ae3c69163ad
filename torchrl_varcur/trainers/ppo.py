"""Where the one-seed trainer lived before one trainer held one seed or many: kept for one
release. Use :mod:`torchrl_varcur.trainers.trainer` (``VarianceTrainer``) and
:mod:`torchrl_varcur.trainers.components`."""

from torchrl_varcur.errors import NonFiniteError
from torchrl_varcur.records.run_dir import is_complete
from torchrl_varcur.trainers.components import (
    EVAL_SEED_OFFSET,
    build_modules,
    deterministic_rollout,
    env_options,
    evaluation_row,
    library_versions,
    make_collector,
    make_eval_env,
    train_cycle,
)
from torchrl_varcur.trainers.trainer import PPOTrainer

__all__ = [
    "EVAL_SEED_OFFSET",
    "NonFiniteError",
    "PPOTrainer",
    "build_modules",
    "deterministic_rollout",
    "env_options",
    "evaluation_row",
    "is_complete",
    "library_versions",
    "make_collector",
    "make_eval_env",
    "train_cycle",
]
