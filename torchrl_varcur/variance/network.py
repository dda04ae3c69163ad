"""The Estimated Variance network: ``var_pred(s) >= 0`` and ``count_pred(s) >= 1`` (spec section 3)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP


class VarianceMLP(nn.Module):
    """An MLP with two outputs mapped to ``softplus(o_0)`` (variance) and ``1 + softplus(o_1)`` (count).

    The thesis' linear head could predict negative variances and counts below 1, which
    made eq. 11's denominator vanish and produced NaN/inf; softplus rules both out.
    Several inputs are concatenated along the last dimension.
    """

    def __init__(self, mlp: nn.Module, init_seed: int | None = None):
        super().__init__()
        self.mlp = mlp
        self.init_seed = init_seed

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.init_seed is not None and _has_lazy_parameters(self.mlp):
            # Lazy layers initialise at the first call: draw from a stream of their own.
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(self.init_seed)
                out = self.mlp(*inputs)
        else:
            out = self.mlp(*inputs)
        var, count = out.split(1, dim=-1)
        return nn.functional.softplus(var), 1.0 + nn.functional.softplus(count)


def _has_lazy_parameters(module: nn.Module) -> bool:
    return any(isinstance(p, nn.parameter.UninitializedParameter) for p in module.parameters())


def make_variance_network(
    in_keys: Sequence = ("observation",),
    *,
    in_features: int | None = None,
    num_cells: Sequence[int] = (64, 64),
    out_keys: Sequence = ("var_pred", "count_pred"),
    seed: int | None = None,
) -> TensorDictModule:
    """A separate tanh MLP (thesis: 64-64) with the softplus head, as a ``TensorDictModule``.

    ``in_features=None`` infers the input size at the first call (lazy layers).
    Several ``in_keys`` are concatenated along the last dimension. With ``seed``, the
    weights are drawn from a generator of their own (now, or at the first call for lazy
    layers), so that adding the network leaves torch's global random stream untouched.
    """
    with torch.random.fork_rng(devices=[], enabled=seed is not None):
        if seed is not None:
            torch.manual_seed(seed)
        mlp = MLP(
            in_features=in_features,
            out_features=2,
            num_cells=list(num_cells),
            activation_class=nn.Tanh,
        )
    return TensorDictModule(
        VarianceMLP(mlp, init_seed=seed), in_keys=list(in_keys), out_keys=list(out_keys)
    )
