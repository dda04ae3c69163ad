"""A Beta distribution rescaled to the action bounds (the thesis' AngoraPy policy)."""

from __future__ import annotations

import torch
from torch import distributions as D

_EPS = 1e-6
_NO_SAMPLE_SHAPE = torch.Size()


class ScaledBeta(D.Distribution):
    """``low + (high - low) * Beta(alpha, beta)``, independent over the last dimension.

    ``log_prob`` and ``entropy`` include the ``-log(high - low)`` Jacobian and sum over the
    action dimensions; the deterministic action is the mean. Values on the bounds are
    moved ``1e-6`` inside before ``log_prob`` so that a sampled boundary action stays finite.

    Examples:
        >>> d = ScaledBeta(torch.full((2,), 2.0), torch.full((2,), 2.0), low=-1.0, high=1.0)
        >>> d.mean
        tensor([0., 0.])
    """

    arg_constraints = {}
    has_rsample = True

    def __init__(
        self, alpha: torch.Tensor, beta: torch.Tensor, low=-1.0, high=1.0, validate_args=None
    ):
        self.base = D.Beta(alpha, beta, validate_args=False)
        self.low = torch.as_tensor(low, dtype=alpha.dtype, device=alpha.device)
        self.high = torch.as_tensor(high, dtype=alpha.dtype, device=alpha.device)
        self._log_width = (self.high - self.low).log().expand(alpha.shape[-1:])
        super().__init__(alpha.shape[:-1], alpha.shape[-1:], validate_args=False)

    def _scale(self, x: torch.Tensor) -> torch.Tensor:
        return self.low + (self.high - self.low) * x

    def rsample(self, sample_shape=_NO_SAMPLE_SHAPE) -> torch.Tensor:
        return self._scale(self.base.rsample(sample_shape))

    def sample(self, sample_shape=_NO_SAMPLE_SHAPE) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        x = ((value - self.low) / (self.high - self.low)).clamp(_EPS, 1 - _EPS)
        return (self.base.log_prob(x) - self._log_width).sum(-1)

    def entropy(self) -> torch.Tensor:
        return (self.base.entropy() + self._log_width).sum(-1)

    @property
    def mean(self) -> torch.Tensor:
        return self._scale(self.base.mean)

    @property
    def mode(self) -> torch.Tensor:
        return self.mean

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mean
