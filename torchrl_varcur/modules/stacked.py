"""K copies of a module run as one: parameters stacked on a leading seed axis, ``torch.vmap``.

This is TorchRL's ensemble recipe (``TensorDict.from_modules`` and ``torch.vmap``, as its
ensemble losses and tensordict's ``EnsembleModule`` do), kept to what a pack of seeds needs
(spec section 12):

* :func:`stack_parameters` stacks the parameters of K modules of one structure into
  ``nn.Parameter`` leaves ``[K, ...]`` and makes each module's parameters views of its row,
  so that each module still runs alone (the per-seed value estimators, checkpoints) and
  sees every update of the stack;
* :func:`vmap_over_seeds` runs a function of one seed's parameters and data on all K rows at
  once (the loss). Nothing mixes rows, so row ``k``'s outputs and gradients are those of
  module ``k`` alone (tested against the modules run one by one);
* :func:`seed_batched_copy` runs a module's ``nn.Linear`` layers as batched matrix products
  on the stack, for the policy at every env step (a quarter of vmap's cost there).

``torch.vmap`` rather than a batched-linear MLP: it runs TorchRL's own modules and losses
unchanged (every diagnostic comes out per seed), and measured on the 64-64 networks it
costs 2.5 x one seed's minibatch update for 8 seeds (``examples/benchmark_train.py``).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn


def stack_parameters(modules: Sequence[nn.Module]) -> tuple[TensorDict, list[str]]:
    """``(params, names)``: the modules' parameters stacked as ``nn.Parameter [K, ...]`` leaves
    of a ``TensorDict`` with ``batch_size=[K]`` (keys nested as the module's), and their names in
    ``modules[0].named_parameters()`` order (an optimizer over ``params`` in that order has
    one module's layout, row by row).

    Afterwards module ``k``'s parameters are (detached) views of row ``k``: an in-place update
    of the stack (an optimizer step) is every module's, ``modules[k].state_dict()`` is row
    ``k`` and ``load_state_dict`` writes into it. Gradients reach the stack only through
    :func:`vmap_over_seeds`. Buffers stay each module's own.
    """
    if not modules:
        raise ValueError("stack_parameters needs at least one module")
    names = [name for name, _ in modules[0].named_parameters()]
    for module in modules[1:]:
        other = [name for name, _ in module.named_parameters()]
        if other != names:
            raise ValueError("the modules to stack must have the same parameters, in order")
    tensors = [dict(m.named_parameters()) for m in modules]
    leaves = {
        name: nn.Parameter(torch.stack([t[name].detach() for t in tensors])) for name in names
    }
    params = TensorDict(leaves, batch_size=[len(modules)]).unflatten_keys(".")
    for k, module in enumerate(modules):
        # Detached views of row k replace the module's own tensors: they share the stack's
        # storage, and stay leaves (TorchRL's hold_out_net toggles requires_grad on them).
        params[k].detach().to_module(module)
    return params, names


def leaves_in_order(params: TensorDictBase, names: Sequence[str]) -> list[torch.Tensor]:
    """The stacked leaves of ``params`` in the order of ``names``."""
    return [params.get(tuple(name.split("."))) for name in names]


def vmap_over_seeds(
    module: nn.Module, function: Callable | None = None, *, randomness: str = "different"
) -> Callable:
    """``f(params, *inputs)`` running ``function(*inputs)`` (default: ``module(*inputs)``) with
    row ``k`` of ``params`` in ``module`` for row ``k`` of every input (``torch.vmap`` over
    the leading seed axis; random draws differ between rows, from torch's global stream)."""
    call = module if function is None else function

    def one_seed(params, *inputs):
        with params.to_module(module):
            return call(*inputs)

    return torch.vmap(one_seed, in_dims=0, randomness=randomness)


class RowLinear(nn.Module):
    """``nn.Linear`` for K seeds at once: row ``k`` of ``x [K, ..., in]`` through
    ``x W_k^T + b_k`` (one ``torch.baddbmm``), with ``W [K, out, in]`` and ``b [K, out]`` the
    stack's own leaves (held, not registered: the stack's owner has them)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None):
        super().__init__()
        self.__dict__["weight"], self.__dict__["bias"] = weight, bias

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k = self.weight.shape[0]
        flat = x.reshape(k, -1, x.shape[-1])
        weight = self.weight.transpose(1, 2)
        if self.bias is None:
            out = torch.bmm(flat, weight)
        else:
            out = torch.baddbmm(self.bias.unsqueeze(1), flat, weight)
        return out.reshape(*x.shape[:-1], out.shape[-1])


def seed_batched_copy(module: nn.Module, params: TensorDictBase) -> nn.Module:
    """A copy of ``module`` that runs K seeds at once on ``[K, ...]`` inputs, without vmap:
    each ``nn.Linear`` becomes a :class:`RowLinear` on the stacked ``params`` (keyed as
    ``module``'s own), everything else (activations, heads, distributions, sampling) runs
    as it is on the extra leading axis. For the pack's policy, called at every env step,
    where vmap's per-operation cost would be most of the call; its outputs equal each seed's
    module to float rounding (tested). Modules with parameters outside ``nn.Linear`` layers
    are refused."""
    batched = copy.deepcopy(module)
    for name, sub in list(batched.named_modules()):
        if isinstance(sub, nn.Linear):
            path = tuple(name.split("."))
            bias = params.get((*path, "bias")) if sub.bias is not None else None
            parent = batched.get_submodule(".".join(path[:-1]))
            setattr(parent, path[-1], RowLinear(params.get((*path, "weight")), bias))
    left = [name for name, _ in batched.named_parameters()]
    if left:
        raise ValueError(f"seed_batched_copy handles nn.Linear parameters only, not {left}")
    return batched


@torch.no_grad()
def clip_grad_norm_per_seed_(groups: Sequence[Sequence[torch.Tensor]], max_norm: float):
    """``torch.nn.utils.clip_grad_norm_`` per seed and per group: in each group, row ``k`` of
    every gradient is scaled by ``min(1, max_norm / (||g_k|| + 1e-6))``, ``||g_k||`` the 2-norm
    over the group's row-``k`` gradients. Returns the norms ``[groups, K]``."""
    norms = []
    for group in groups:
        grads = [p.grad for p in group if p.grad is not None]
        if not grads:
            continue
        k = grads[0].shape[0]
        per_tensor = torch.stack([torch.linalg.vector_norm(g.reshape(k, -1), dim=1) for g in grads])
        norm = torch.linalg.vector_norm(per_tensor, dim=0)
        coef = (max_norm / (norm + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(coef.reshape(k, *(1,) * (g.dim() - 1)))
        norms.append(norm)
    return torch.stack(norms) if norms else torch.zeros(0)


__all__ = [
    "RowLinear",
    "clip_grad_norm_per_seed_",
    "seed_batched_copy",
    "leaves_in_order",
    "stack_parameters",
    "vmap_over_seeds",
]
