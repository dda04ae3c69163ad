"""Reward-variance signals: functional core, TensorDict estimators, the variance network."""

from torchrl_varcur.variance.estimators import (
    AbsoluteRewardBonus,
    PooledVarianceEstimator,
    TDVarianceEstimator,
    TrueVarianceEstimator,
    UniformNoiseBonus,
    VarianceBonusBase,
)
from torchrl_varcur.variance.network import VarianceMLP, make_variance_network

__all__ = [
    "AbsoluteRewardBonus",
    "PooledVarianceEstimator",
    "TDVarianceEstimator",
    "TrueVarianceEstimator",
    "UniformNoiseBonus",
    "VarianceBonusBase",
    "VarianceMLP",
    "make_variance_network",
]
