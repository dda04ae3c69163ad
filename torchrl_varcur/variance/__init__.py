"""Reward-variance signals: functional core, TensorDict estimators, the variance network."""

from torchrl_varcur.variance.estimators import (
    AbsoluteRewardBonus,
    PooledVarianceEstimator,
    TDVarianceEstimator,
    TrueVarianceEstimator,
    UniformNoiseBonus,
    VarianceSignal,
)
from torchrl_varcur.variance.network import VarianceMLP, make_variance_network

__all__ = [
    "AbsoluteRewardBonus",
    "PooledVarianceEstimator",
    "TDVarianceEstimator",
    "TrueVarianceEstimator",
    "UniformNoiseBonus",
    "VarianceSignal",
    "VarianceMLP",
    "make_variance_network",
]


def __getattr__(name: str):  # the names before issue 19's renames, for one release
    from torchrl_varcur._deprecated import renamed

    return renamed(__name__, name)
