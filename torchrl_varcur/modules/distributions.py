"""A Beta distribution rescaled to the action bounds (the thesis' AngoraPy policy)."""

from __future__ import annotations

import torch
from torch import distributions as D

_EPS = 1e-6
_NO_SAMPLE_SHAPE = torch.Size()


class ScaledBeta(D.Distribution):
    """``low + (high - low) * Beta(alpha, beta)``, independent over the last dimension.

    ``log_prob`` and ``entropy`` include the ``-log(high - low)`` Jacobian and sum over the
    action dimensions; with ``generators`` (one per row of the leading batch dimension), row
    ``k`` is sampled from ``generators[k]`` (a pack of seeds, each from its own stream); the deterministic action is the mean, ``mode`` the density's peak. Values on the bounds are
    moved ``1e-6`` inside before ``log_prob`` so that a sampled boundary action stays finite.

    Examples:
        >>> d = ScaledBeta(torch.full((2,), 2.0), torch.full((2,), 2.0), low=-1.0, high=1.0)
        >>> d.mean
        tensor([0., 0.])
    """

    arg_constraints = {}
    has_rsample = True

    def __init__(
        self,
        alpha: torch.Tensor,
        beta: torch.Tensor,
        low=-1.0,
        high=1.0,
        validate_args=None,
        generators=None,
    ):
        # Written out rather than wrapping torch's Beta (a Dirichlet over a stacked pair):
        # the policy builds one per env step and per minibatch, and the wrapper's checks and
        # stacking cost more than the arithmetic.
        self.alpha, self.beta = alpha, beta
        # A pack of seeds (spec section 12): row k of the batch draws from generators[k].
        self.generators = None if generators is None else list(generators)
        if self.generators is not None and alpha.shape[0] != len(self.generators):
            raise ValueError(
                f"{len(self.generators)} generators for a batch of {alpha.shape[0]} rows"
            )
        self.low = torch.as_tensor(low, dtype=alpha.dtype, device=alpha.device)
        self.width = torch.as_tensor(high, dtype=alpha.dtype, device=alpha.device) - self.low
        super().__init__(alpha.shape[:-1], alpha.shape[-1:], validate_args=False)

    @property
    def high(self) -> torch.Tensor:
        return self.low + self.width

    def _scale(self, x: torch.Tensor) -> torch.Tensor:
        return self.low + self.width * x

    def rsample(self, sample_shape=_NO_SAMPLE_SHAPE) -> torch.Tensor:
        """``X = G_a / (G_a + G_b)`` with ``G ~ Gamma(alpha | beta, 1)``, reparameterised
        through torch's implicit Gamma gradient."""
        shape = self._extended_shape(sample_shape)
        if self.generators is None:
            g_a = torch._standard_gamma(self.alpha.expand(shape))
            g_b = torch._standard_gamma(self.beta.expand(shape))
            return self._scale(g_a / (g_a + g_b))
        if len(sample_shape):
            raise ValueError("a ScaledBeta with per-row generators samples one value per row")
        # Row by row, alpha's then beta's draws from the row's own generator: the order a
        # distribution of that row alone draws them from its stream.
        rows = []
        for alpha, beta, generator in zip(self.alpha, self.beta, self.generators, strict=True):
            g_a = torch._standard_gamma(alpha, generator=generator)
            g_b = torch._standard_gamma(beta, generator=generator)
            rows.append(g_a / (g_a + g_b))
        return self._scale(torch.stack(rows))

    def sample(self, sample_shape=_NO_SAMPLE_SHAPE) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """``sum_i (a-1) log x + (b-1) log(1-x) - log B(a, b) - log(high - low)``."""
        a, b = self.alpha, self.beta
        x = ((value - self.low) / self.width).clamp(_EPS, 1 - _EPS)
        log_beta_fn = torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(a + b)
        return ((a - 1) * x.log() + (b - 1) * torch.log1p(-x) - log_beta_fn - self.width.log()).sum(
            -1
        )

    def entropy(self) -> torch.Tensor:
        """``sum_i log B(a, b) - (a-1) psi(a) - (b-1) psi(b) + (a+b-2) psi(a+b) + log(high - low)``."""
        a, b = self.alpha, self.beta
        total = a + b
        log_beta_fn = torch.lgamma(a) + torch.lgamma(b) - torch.lgamma(total)
        h = (
            log_beta_fn
            - (a - 1) * torch.digamma(a)
            - (b - 1) * torch.digamma(b)
            + (total - 2) * torch.digamma(total)
        )
        return (h + self.width.log()).sum(-1)

    @property
    def mean(self) -> torch.Tensor:
        return self._scale(self.alpha / (self.alpha + self.beta))

    @property
    def mode(self) -> torch.Tensor:
        """``(a - 1) / (a + b - 2)`` rescaled: the density's peak (``a, b > 1``, as
        ``1 + softplus`` gives; the mean where that does not hold)."""
        a, b = self.alpha, self.beta
        unimodal = (a > 1) & (b > 1)
        peak = (a - 1) / torch.where(unimodal, a + b - 2, torch.ones_like(a))
        return self._scale(torch.where(unimodal, peak, a / (a + b)))

    @property
    def deterministic_sample(self) -> torch.Tensor:
        return self.mean
