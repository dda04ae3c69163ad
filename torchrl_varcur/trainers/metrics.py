"""Where this lived before the record format moved to :mod:`torchrl_varcur.records.metrics`
(no torch there): kept for one release."""

import warnings

from torchrl_varcur.records.metrics import *  # noqa: F403
from torchrl_varcur.records.metrics import __all__ as _names

warnings.warn(
    "torchrl_varcur.trainers.metrics is now torchrl_varcur.records.metrics",
    DeprecationWarning,
    stacklevel=2,
)
__all__ = list(_names)
