"""The variance networks: Estimated Variance's ``var_pred(s) >= 0`` and ``count_pred(s) >= 1``
(spec section 3), and TD return variance's ``J(s) >= 0`` (spec section 10)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from torchrl_varcur.modules.models import orthogonal_init_


class VarianceMLP(nn.Module):
    """An MLP with outputs mapped to ``softplus(o_0)`` (a variance) and, with two outputs,
    ``1 + softplus(o_1)`` (a count).

    The thesis' linear head could predict negative variances and counts below 1, which
    made eq. 11's denominator vanish and produced NaN/inf; softplus rules both out.
    Several inputs are concatenated along the last dimension.
    """

    def __init__(self, mlp: nn.Module):
        super().__init__()
        self.mlp = mlp

    def forward(self, *inputs: torch.Tensor):
        out = self.mlp(*inputs)
        if out.shape[-1] == 1:
            return nn.functional.softplus(out)
        var, count = out.split(1, dim=-1)
        return nn.functional.softplus(var), 1.0 + nn.functional.softplus(count)


def make_variance_network(
    in_keys: Sequence,
    in_features: int,
    *,
    num_cells: Sequence[int] = (64, 64),
    out_keys: Sequence = ("var_pred", "count_pred"),
    seed: int | None = None,
) -> TensorDictModule:
    """The separate tanh MLP (thesis: 64-64) with the softplus head, as a ``TensorDictModule``.

    Two ``out_keys`` (default): EV's variance and count; one (e.g. ``("return_variance",)``):
    a variance only, as TD return variance's ``J``.

    Orthogonal initialisation as the policy and value networks (spec section 7): gain
    ``sqrt(2)`` on hidden layers, 1 on the output, zero biases. ``in_features`` is the size
    of the concatenated ``in_keys``. With ``seed``, the weights are drawn from a generator of
    their own, so that adding the network leaves torch's global random stream untouched.
    """
    if len(out_keys) not in (1, 2):
        raise ValueError(
            f"out_keys must name 1 (variance) or 2 (variance, count) outputs, got {out_keys!r}"
        )
    if not isinstance(in_features, int) or in_features < 1:
        raise ValueError(f"in_features must be an integer >= 1, got {in_features!r}")
    with torch.random.fork_rng(devices=[], enabled=seed is not None):
        if seed is not None:
            torch.manual_seed(seed)
        mlp = orthogonal_init_(
            MLP(
                in_features=in_features,
                out_features=len(out_keys),
                num_cells=list(num_cells),
                activation_class=nn.Tanh,
            ),
            out_gain=1.0,
        )
    return TensorDictModule(VarianceMLP(mlp), in_keys=list(in_keys), out_keys=list(out_keys))
