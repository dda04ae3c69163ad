"""K copies of a module run as one: parameters stacked on a leading seed axis.

TorchRL's ensemble recipe (stacked parameters in a ``TensorDict``, swapped into one module
with ``to_module`` under ``torch.vmap``, as its ensemble losses and tensordict's
``EnsembleModule`` do), kept to what a pack of seeds needs (spec section 12). Each seed
keeps its own modules, so that its checkpoint is its single run's; the calls, and where a
pack holds them as :class:`StackedParameters`, the parameters' storage, its optimizer and
the gradient clipping are batched, row by row:

* :func:`stack_parameters` stacks K modules' parameters into one ``[K, ...]`` TensorDict,
  differentiably (a gradient of the stack reaches each module's own tensors);
  :class:`ParameterStack` does it for repeated calls;
* :class:`StackedParameters` holds K modules' parameters as the rows of one leaf tensor per
  parameter, each module's ``nn.Parameter`` a view of its row: a pack's update runs on the
  leaves, with one optimizer over them (12 tensors for Adam, not K x 12) and no stack per
  minibatch;
* :func:`vmap_over_seeds` runs a function of one seed's parameters and data on all K rows at
  once (TorchRL's loss). Nothing mixes rows, so row ``k``'s outputs and gradients are those
  of module ``k`` alone (tested against the modules run one by one);
* :func:`seed_batched_copy` runs a module's ``nn.Linear`` layers as batched matrix products
  on stacked weights (:func:`bind_stacked` points them at another stack), and
  :class:`PackPolicy` builds the pack's policy on it, each seed sampling from its own
  :class:`SeedStream` (``examples/benchmark_train.py`` times it).

The update uses the batched copy too, for a whole loss whose reductions are then taken per
seed (:class:`~torchrl_varcur.objectives.packed.PackedVarianceLoss`): vmap's per-operation
cost was about 30 % of an 8-seed ``angorapy`` minibatch (``docs/results/packing/``). vmap
over TorchRL's loss stays for losses that the batched one does not cover, and as its
reference in the tests.
"""

from __future__ import annotations

import copy
import inspect
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn


def stack_parameters(modules: Sequence[nn.Module], names: Sequence[str]) -> TensorDict:
    """The modules' parameters ``names`` stacked (``torch.stack``, differentiable: a gradient
    reaches each module's own tensors), as a ``TensorDict`` with ``batch_size=[K]`` keyed as
    the modules' (``params.to_module(modules[0])`` puts a row in place)."""
    return ParameterStack(modules, names)()


def _named_parameters_alike(modules: Sequence[nn.Module]) -> list[dict[str, nn.Parameter]]:
    # Each module's named parameters; the modules must have the same ones, in order.
    tensors = [dict(m.named_parameters()) for m in modules]
    for t in tensors[1:]:
        if list(t) != list(tensors[0]):
            raise ValueError("the modules to stack must have the same parameters, in order")
    return tensors


class ParameterStack:
    """:func:`stack_parameters` for repeated calls: the modules' tensors are looked up once
    (walking a loss's modules for its parameters costs more than stacking them), and each
    call stacks their current values.

    Args:
        modules: K modules with the same parameters, in order.
        names: the parameters to stack (e.g. all of ``modules[0].named_parameters()``).
    """

    def __init__(self, modules: Sequence[nn.Module], names: Sequence[str]):
        tensors = _named_parameters_alike(modules)
        self._rows = {name: [t[name] for t in tensors] for name in names}
        self._num = len(modules)

    def __call__(self) -> TensorDict:
        stacked = {name: torch.stack(rows) for name, rows in self._rows.items()}
        return TensorDict(stacked, batch_size=[self._num]).unflatten_keys(".")


#: Floats in a unit of a stacked leaf's row (64 bytes: a cache line, two AVX2 vectors, one
#: AVX-512 vector). Every seed's row is padded to whole units, so that torch's fused Adam,
#: which steps whole vectors and then a scalar tail, and splits its work at cache lines,
#: treats every element of a row alike wherever the row sits in the pack: a seed's numbers
#: do not depend on its place (one process, or a part of a split pack).
ROW_UNIT = 16


class StackedParameters:
    """K modules' parameters held as the rows of one leaf tensor per parameter: a pack's
    update then runs on K stacked tensors per name (no stack per minibatch) and one
    optimizer over the leaves (one fused Adam step per name, not per seed and name).

    Each module's ``nn.Parameter`` becomes a view of its row (``p.data``): what a seed's
    modules compute, load or copy into their parameters is their row of the leaves, and an
    optimizer step on the leaves is visible in every seed's modules. Rows do not mix: row
    ``k`` of a gradient is module ``k``'s, so an optimizer whose step is elementwise (Adam)
    gives each seed its own step, with one step count for all of them. Two cautions: a
    module's ``state_dict`` holds views of the whole leaves (clone them before saving one
    seed alone), and a write through a module's parameter is not seen by autograd (the
    parameter has its own version counter): write between a backward and the next forward,
    or through the leaves. All parameters must require gradients (the leaves do).

    Args:
        modules: K modules with the same parameters, in order.
        names: the parameters to hold (e.g. all of ``modules[0].named_parameters()``).

    Attributes:
        leaves: one ``[K, width]`` leaf per name, in ``names`` order (``width``: the
            parameter's number of elements, padded to whole :data:`ROW_UNIT`; the padding
            stays zero: it receives zero gradients).
    """

    def __init__(self, modules: Sequence[nn.Module], names: Sequence[str]):
        tensors = _named_parameters_alike(modules)
        self.names = list(names)
        self._num = len(modules)
        self.shapes = [tensors[0][name].shape for name in self.names]
        no_grad = [n for t in tensors for n in self.names if not t[n].requires_grad]
        if no_grad:
            raise ValueError(f"StackedParameters trains every row: {no_grad} require no grad")
        self.leaves = []
        with torch.no_grad():
            for name, shape in zip(self.names, self.shapes, strict=True):
                numel = shape.numel()
                width = -(-numel // ROW_UNIT) * ROW_UNIT
                leaf = tensors[0][name].new_zeros(self._num, width)
                for k, t in enumerate(tensors):
                    leaf[k, :numel] = t[name].reshape(-1)
                    t[name].data = leaf[k, :numel].view(shape)
                self.leaves.append(leaf.requires_grad_())
        # The views, taken once: they stay views of the leaves (an optimizer steps the leaves
        # in place), and autograd takes a view's gradient to its leaf at every backward.
        pairs = enumerate(zip(self.names, self.leaves, strict=True))
        views = {name: self.view(i, leaf) for i, (name, leaf) in pairs}
        self._views = TensorDict(views, batch_size=[self._num]).unflatten_keys(".")

    def view(self, i: int, tensor: torch.Tensor) -> torch.Tensor:
        """``tensor [K, width]`` (leaf ``i``, its gradient or optimizer state) as ``[K, *shape]``."""
        shape = self.shapes[i]
        return tensor[:, : shape.numel()].view(self._num, *shape)

    def row(self, i: int, tensor: torch.Tensor, k: int) -> torch.Tensor:
        """Seed ``k``'s part of ``tensor [K, width]`` (leaf ``i``'s layout), in its shape."""
        shape = self.shapes[i]
        return tensor[k, : shape.numel()].view(shape)

    def __call__(self) -> TensorDict:
        """The leaves as ``[K, *shape]`` views (differentiable: a gradient reaches the
        leaves), keyed as the modules' (as :func:`stack_parameters` gives them); the same
        views at every call (read them, do not set into them)."""
        return self._views

    @torch.no_grad()
    def clip_grad_norm_(self, groups: Sequence[Sequence[int]], max_norm: float) -> None:
        """``torch.nn.utils.clip_grad_norm_(group, max_norm)`` of each seed's own gradient,
        for each group of leaves (indices): per row, ``g *= min(1, max_norm / (||g|| +
        1e-6))`` with ``||g||`` the 2-norm over the group's tensors."""
        for group in groups:
            grads = [self.leaves[i].grad for i in group if self.leaves[i].grad is not None]
            if not grads:
                continue
            norms = torch.stack([torch.linalg.vector_norm(g, dim=1) for g in grads], dim=1)
            coef = (max_norm / (torch.linalg.vector_norm(norms, dim=1) + 1e-6)).clamp(max=1.0)
            for g in grads:
                g.mul_(coef[:, None])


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
    ``x W_k^T + b_k`` (one ``torch.baddbmm``), with ``W [K, out, in]`` and ``b [K, out]``
    stacked weights (held, not registered: :class:`PackPolicy` refreshes them)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None):
        super().__init__()
        self.__dict__["weight"], self.__dict__["bias"] = weight, bias

    def bind(self, weight: torch.Tensor, bias: torch.Tensor | None) -> None:
        """Hold other stacked weights (e.g. a differentiable stack for an update)."""
        self.__dict__["weight"], self.__dict__["bias"] = weight, bias

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k = self.weight.shape[0]
        if x.shape[0] != k:
            raise ValueError(
                f"RowLinear of {k} seeds needs inputs [{k}, ..., in], got {tuple(x.shape)}"
            )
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


def row_linears(batched: nn.Module) -> list[tuple[tuple[str, ...], RowLinear]]:
    """The :class:`RowLinear` layers of a :func:`seed_batched_copy`, with their paths."""
    return [
        (tuple(name.split(".")), layer)
        for name, layer in batched.named_modules()
        if isinstance(layer, RowLinear)
    ]


def bind_stacked(layers: Sequence[tuple[tuple[str, ...], RowLinear]], params) -> None:
    """Point the layers (:func:`row_linears`) at the stacked tensors of ``params`` (keyed as
    the module's own, as :func:`stack_parameters` gives them)."""
    for path, layer in layers:
        bias = params.get((*path, "bias")) if layer.bias is not None else None
        layer.bind(params.get((*path, "weight")), bias)


class SeedStream:
    """One seed's own random stream: a ``torch.Generator`` seeded as ``torch.manual_seed(seed)``
    seeds torch's global one (the same sequence), so that a seed's draws (actions, shuffles)
    follow its single run's stream and no other seed's. Draws that cannot take a generator
    run under ``with stream:``, which swaps the global state for the stream's and back.

    Args:
        seed: the seed.
    """

    def __init__(self, seed: int):
        self.generator = torch.Generator().manual_seed(int(seed))
        self._outer = None

    @property
    def state(self) -> torch.Tensor:
        """The stream's state (``torch.get_rng_state``'s format)."""
        return self.generator.get_state()

    @state.setter
    def state(self, value: torch.Tensor) -> None:
        self.generator.set_state(value)

    def __enter__(self) -> SeedStream:
        self._outer = torch.get_rng_state()
        torch.set_rng_state(self.generator.get_state())
        return self

    def __exit__(self, *exc) -> None:
        self.generator.set_state(torch.get_rng_state())
        torch.set_rng_state(self._outer)


class PackPolicy(TensorDictModuleBase):
    """A probabilistic actor for K seeds at once on a ``[K, N]`` env: the distribution's
    parameters of every seed from one batched network (:func:`seed_batched_copy`), then each
    seed's sample drawn from its own :class:`SeedStream`: in one call where the distribution
    takes per-row generators (:class:`~torchrl_varcur.modules.distributions.ScaledBeta`),
    else row by row with the global stream swapped for the seed's.
    Rows marked in ``frozen`` (stopped seeds) act with zeros.

    Args:
        actors: the K seeds' ``ProbabilisticActor`` (parameter module, then probabilistic module).
        streams: K :class:`SeedStream`.
    """

    def __init__(self, actors: Sequence[TensorDictModuleBase], streams):
        super().__init__()
        nets = [actor.module[0] for actor in actors]
        self.__dict__["_nets"] = nets  # the seeds' own parameter modules (not submodules)
        self._names = [name for name, _ in nets[0].named_parameters()]
        with torch.no_grad():  # a copy, refreshed from the seeds' parameters (refresh)
            self._stack = stack_parameters(nets, self._names).clone()
        self.net = seed_batched_copy(nets[0], self._stack)
        self.streams = list(streams)
        # The probabilistic module has no parameters: one for every seed. A distribution that
        # takes per-row generators (ScaledBeta) samples every seed in one call; others draw
        # row by row under each seed's stream.
        self.sample = copy.deepcopy(actors[0].module[-1])
        kwargs = self.sample.distribution_kwargs
        self._per_row_generators = (
            "generators" in inspect.signature(self.sample.distribution_class).parameters
        )
        if self._per_row_generators:
            kwargs["generators"] = [stream.generator for stream in self.streams]
        self.frozen = torch.zeros(len(self.streams), dtype=torch.bool)
        self.in_keys = list(actors[0].in_keys)
        self.out_keys = list(dict.fromkeys([*self.net.out_keys, *self.sample.out_keys]))

    @torch.no_grad()
    def refresh(self) -> None:
        """Copy the seeds' current parameters into the batched network: call it whenever they
        change (the pack does, after each update and each restore), not at every step."""
        tensors = [dict(net.named_parameters()) for net in self._nets]
        for name in self._names:
            torch.stack([t[name] for t in tensors], out=self._stack.get(tuple(name.split("."))))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the actor's outputs (``action``, its log-probability, the parameters)."""
        self.net(tensordict)
        if self._per_row_generators:
            out = self.sample(tensordict.select(*self.sample.in_keys))
        else:
            rows = []
            for k, stream in enumerate(self.streams):
                with stream:
                    rows.append(self.sample(tensordict[k].select(*self.sample.in_keys)))
            out = torch.stack(rows)
        if self.frozen.any():
            action = out.get("action")
            out.set(
                "action", torch.where(self.frozen.view(-1, *(1,) * (action.dim() - 1)), 0.0, action)
            )
        return tensordict.update(out.exclude(*self.sample.in_keys))


__all__ = [
    "PackPolicy",
    "ParameterStack",
    "RowLinear",
    "SeedStream",
    "StackedParameters",
    "bind_stacked",
    "row_linears",
    "seed_batched_copy",
    "stack_parameters",
    "vmap_over_seeds",
]
