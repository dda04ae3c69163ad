"""PPO losses with the reward-variance term, the variance step around GAE, and the variant table."""

from torchrl_varcur.objectives.ppo_variance import (
    PLACEMENTS,
    ClipPPOVarianceLoss,
    input_features,
    make_signal,
)
from torchrl_varcur.objectives.value import WithVarianceSignal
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
    "WithVarianceSignal",
    "get_form",
    "get_variant",
    "input_features",
    "make_signal",
    "realise",
]


def __getattr__(name: str):  # the names before issue 19's renames, for one release
    from torchrl_varcur._deprecated import renamed

    return renamed(__name__, name)
