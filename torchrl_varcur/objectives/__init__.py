"""PPO losses with the reward-variance term, and the thesis' variant table."""

from torchrl_varcur.objectives.ppo_variance import PLACEMENTS, ClipPPOVarianceLoss, make_estimator
from torchrl_varcur.objectives.variants import FORMS, VARIANTS, Form, Variant, get_form, get_variant

__all__ = [
    "FORMS",
    "PLACEMENTS",
    "VARIANTS",
    "ClipPPOVarianceLoss",
    "Form",
    "Variant",
    "get_form",
    "get_variant",
    "make_estimator",
]
