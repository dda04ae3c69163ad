"""Every error the package raises on purpose, in one place (no torch, no Hydra).

Each names what was wrong and what to do instead; the training app exits with code 2 for a
refusal before any work (``ConfigError``), 1 for a run that failed or stopped.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A training config that cannot run; the message names the key and the valid choices."""


class RunDirError(OSError):
    """A run's file could not be written (read-only directory, full disk, ...): the message
    names the file and the operating system's reason."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded (missing, truncated, corrupt)."""


class SummaryError(ValueError):
    """A ``summary.json`` that cannot be read."""


class NonFiniteError(RuntimeError):
    """A non-finite loss, parameter or observation; the run stops at the last good checkpoint."""


class DegreesOfFreedomError(AssertionError):
    """The residual degrees of freedom are not runs minus groups: not one observation per run."""


class DivergenceError(RuntimeError):
    """A run that trained to its end while diverging (a loss term beyond any sane scale):
    its record is complete and says so (``summary.json``'s ``warnings``); the app fails."""


class PlanError(ValueError):
    """A ``study.yaml`` that does not describe a study, or a checkout that is not its code."""


__all__ = [
    "CheckpointError",
    "ConfigError",
    "DegreesOfFreedomError",
    "DivergenceError",
    "NonFiniteError",
    "PlanError",
    "RunDirError",
    "SummaryError",
]
