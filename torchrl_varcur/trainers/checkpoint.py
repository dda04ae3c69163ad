"""Where this lived before the record format moved to :mod:`torchrl_varcur.records.files`
(no torch there): kept for one release."""

import warnings

from torchrl_varcur.records.files import *  # noqa: F403
from torchrl_varcur.records.files import __all__ as _names

warnings.warn(
    "torchrl_varcur.trainers.checkpoint is now torchrl_varcur.records.files",
    DeprecationWarning,
    stacklevel=2,
)
__all__ = list(_names)
