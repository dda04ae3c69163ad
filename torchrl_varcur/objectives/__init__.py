"""PPO losses with the reward-variance term, the variance step around GAE, and the variant table."""

from torchrl_varcur.objectives.ppo_variance import (
    PLACEMENTS,
    ClipPPOVarianceLoss,
    input_features,
    make_estimator,
)
from torchrl_varcur.objectives.value import VarianceValueEstimator
from torchrl_varcur.objectives.variants import (
    FORMS,
    VARIANTS,
    Form,
    VarianceSpec,
    Variant,
    get_form,
    get_variant,
    realise,
)

__all__ = [
    "FORMS",
    "PLACEMENTS",
    "VARIANTS",
    "ClipPPOVarianceLoss",
    "Form",
    "Variant",
    "VarianceSpec",
    "VarianceValueEstimator",
    "get_form",
    "get_variant",
    "input_features",
    "make_estimator",
    "realise",
]
