"""Where this lived before the record format moved to :mod:`torchrl_varcur.records.run_dir`
(no torch there): kept for one release."""

import warnings

from torchrl_varcur.records.run_dir import *  # noqa: F403
from torchrl_varcur.records.run_dir import __all__ as _names

warnings.warn(
    "torchrl_varcur.trainers.run_dir is now torchrl_varcur.records.run_dir",
    DeprecationWarning,
    stacklevel=2,
)
__all__ = list(_names)
