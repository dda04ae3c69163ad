"""Names kept for one release after a rename (issue 19: one noun per concept)."""

from __future__ import annotations

import importlib
import warnings

#: old name -> (module, new name)
RENAMED = {
    "VarianceBonusBase": ("torchrl_varcur.variance.estimators", "VarianceSignal"),
    "VarianceValueEstimator": ("torchrl_varcur.objectives.value", "WithVarianceSignal"),
    "make_estimator": ("torchrl_varcur.objectives.ppo_variance", "make_signal"),
}


def renamed(module_name: str, name: str):
    """The object ``name`` was renamed to, with a DeprecationWarning; AttributeError else
    (for a module's ``__getattr__``)."""
    if name not in RENAMED:
        raise AttributeError(f"module {module_name!r} has no attribute {name!r}")
    where, new = RENAMED[name]
    warnings.warn(f"{name} is now {new} ({where})", DeprecationWarning, stacklevel=3)
    return getattr(importlib.import_module(where), new)
