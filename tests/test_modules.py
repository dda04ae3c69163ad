"""ScaledBeta against torch's own Beta, affinely transformed, and against the Beta moments."""

import pytest
import torch
from torch import distributions as D

from torchrl_varcur.modules import ScaledBeta

LOW, HIGH = torch.tensor([-1.0, 0.0, -2.0]), torch.tensor([1.0, 0.5, 3.0])


def params(seed=0, batch=(64,)):
    g = torch.Generator().manual_seed(seed)
    alpha = 1 + 4 * torch.rand(*batch, 3, generator=g, dtype=torch.float64)
    beta = 1 + 4 * torch.rand(*batch, 3, generator=g, dtype=torch.float64)
    return alpha, beta


def reference(alpha, beta):
    affine = D.AffineTransform(LOW.double(), (HIGH - LOW).double())
    return D.Independent(D.TransformedDistribution(D.Beta(alpha, beta), [affine]), 1)


def test_log_prob_and_entropy_equal_torch_beta_affinely_transformed():
    alpha, beta = params()
    ours, ref = ScaledBeta(alpha, beta, low=LOW, high=HIGH), reference(alpha, beta)
    value = ref.sample()
    torch.testing.assert_close(ours.log_prob(value), ref.log_prob(value), rtol=1e-10, atol=1e-10)
    width = (HIGH - LOW).double().log().sum()
    torch.testing.assert_close(ours.entropy(), D.Beta(alpha, beta).entropy().sum(-1) + width)
    torch.testing.assert_close(ours.mean, LOW + (HIGH - LOW) * alpha / (alpha + beta))
    assert ours.batch_shape == (64,) and ours.event_shape == (3,)


def test_log_prob_stays_finite_on_the_bounds():
    alpha, beta = params(batch=(2,))
    d = ScaledBeta(alpha, beta, low=LOW, high=HIGH)
    assert torch.isfinite(d.log_prob(torch.stack([LOW, HIGH]).double())).all()


def test_samples_have_the_beta_moments_and_a_reparameterised_gradient():
    torch.manual_seed(0)
    alpha = torch.tensor([2.0, 1.0, 4.0], requires_grad=True)
    beta = torch.tensor([3.0, 1.5, 1.0])
    d = ScaledBeta(alpha, beta, low=LOW, high=HIGH)
    x = d.rsample((200_000,))
    assert ((x >= LOW) & (x <= HIGH)).all()
    unit = (x - LOW) / (HIGH - LOW)
    a, b = alpha.detach(), beta
    torch.testing.assert_close(unit.mean(0), a / (a + b), rtol=0, atol=4e-3)
    var = a * b / ((a + b) ** 2 * (a + b + 1))
    torch.testing.assert_close(unit.var(0), var, rtol=0.03, atol=0)
    # d E[X] / d alpha = beta / (alpha + beta)^2, estimated through the samples.
    unit.mean(0).sum().backward()
    torch.testing.assert_close(alpha.grad, b / (a + b) ** 2, rtol=0.05, atol=0)


@pytest.mark.parametrize("shape", [(), (5,)])
def test_sample_shape(shape):
    alpha, beta = params(batch=(4,))
    assert ScaledBeta(alpha, beta, low=LOW, high=HIGH).sample(shape).shape == (*shape, 4, 3)


def test_mode_is_the_density_peak():
    alpha, beta = params(batch=(16,))
    d = ScaledBeta(alpha, beta, low=LOW, high=HIGH)
    # The log-density is largest at the mode: compare with a dense grid per dimension.
    grid = torch.linspace(0, 1, 20001, dtype=torch.float64)[1:-1]
    unit = D.Beta(alpha[..., None], beta[..., None]).log_prob(grid)  # [16, 3, G]
    peak = grid[unit.argmax(-1)]
    torch.testing.assert_close((d.mode - LOW) / (HIGH - LOW), peak, rtol=0, atol=1e-4)
