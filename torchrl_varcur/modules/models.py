"""Separate tanh MLPs for policy and value (spec section 7), with orthogonal initialisation."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from torchrl_varcur.modules.distributions import ScaledBeta

POLICIES = ("beta", "tanh_normal")


def orthogonal_init_(mlp: nn.Module, out_gain: float) -> nn.Module:
    """Orthogonal weights (gain sqrt(2) for hidden layers, ``out_gain`` for the last), zero biases."""
    linears = [m for m in mlp.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(linears):
        nn.init.orthogonal_(layer.weight, gain=out_gain if i == len(linears) - 1 else 2**0.5)
        nn.init.zeros_(layer.bias)
    return mlp


class BetaParams(nn.Module):
    """Splits ``2k`` outputs into ``alpha, beta = 1 + softplus(.)`` (unimodal Beta)."""

    def forward(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        a, b = out.chunk(2, dim=-1)
        return 1.0 + nn.functional.softplus(a), 1.0 + nn.functional.softplus(b)


def make_actor(
    in_keys: Sequence,
    in_features: int,
    action_spec: TensorSpec,
    *,
    policy: str = "beta",
    num_cells=(64, 64),
    out_gain: float = 0.01,
) -> ProbabilisticActor:
    """The policy: an MLP to a Beta (or TanhNormal) rescaled to the action bounds.

    ``out_gain`` is the orthogonal gain of the last layer: 0.01 (ours: a near-uniform
    initial policy, as in most PPO code) or 1 (the thesis' AngoraPy).
    """
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    act_dim = action_spec.shape[-1]
    mlp = orthogonal_init_(
        MLP(
            in_features=in_features,
            out_features=2 * act_dim,
            num_cells=list(num_cells),
            activation_class=nn.Tanh,
        ),
        out_gain=out_gain,
    )
    low = action_spec.space.low.reshape(-1, act_dim)[0]
    high = action_spec.space.high.reshape(-1, act_dim)[0]
    if policy == "beta":
        head, params, dist, kwargs = (
            BetaParams(),
            ["alpha", "beta"],
            ScaledBeta,
            {"low": low, "high": high},
        )
    else:
        head, params, dist, kwargs = (
            NormalParamExtractor(),
            ["loc", "scale"],
            TanhNormal,
            {"low": low, "high": high},
        )
    module = TensorDictModule(nn.Sequential(mlp, head), in_keys=list(in_keys), out_keys=params)
    return ProbabilisticActor(
        module,
        in_keys=params,
        distribution_class=dist,
        distribution_kwargs=kwargs,
        return_log_prob=True,
        spec=action_spec,
    )


def make_critic(in_keys: Sequence, in_features: int, *, num_cells=(64, 64)) -> ValueOperator:
    """The state-value network ``V(s)``, a separate tanh MLP."""
    mlp = MLP(
        in_features=in_features, out_features=1, num_cells=list(num_cells), activation_class=nn.Tanh
    )
    return ValueOperator(orthogonal_init_(mlp, out_gain=1.0), in_keys=list(in_keys))
