"""PPO losses with the reward-variance term, the variance step around GAE, and the variant table.

Names load their module on first use (PEP 562): the variant table
(:mod:`~torchrl_varcur.objectives.variants`) is plain Python, so reading a run's record
(labels, what a variant realised) needs no torch.
"""

import importlib

_WHERE = {
    "PLACEMENTS": "ppo_variance",
    "ClipPPOVarianceLoss": "ppo_variance",
    "input_features": "ppo_variance",
    "make_signal": "ppo_variance",
    "WithVarianceSignal": "value",
    "FORMS": "variants",
    "VARIANTS": "variants",
    "Form": "variants",
    "VarianceSpec": "variants",
    "Variant": "variants",
    "get_form": "variants",
    "get_variant": "variants",
    "realise": "variants",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    from torchrl_varcur._deprecated import renamed  # the names before issue 19's renames

    return renamed(__name__, name)


__all__ = sorted(_WHERE)
