"""Running normalisation for the trainer's envs: observations and discounted-return reward scaling.

Both keep their statistics in :class:`RunningMoments` (Chan et al.'s parallel update of
count, mean and M2, in float64), so they checkpoint through ``state_dict()``. The moments
are updated through NumPy views of their buffers: the reward scaling merges a batch at every
env step, where a dozen torch calls on 12 numbers cost more than the rest of the transform.

* :class:`RunningObservationNorm` is TorchRL's ``ObservationNorm`` (a fast affine map) whose
  ``loc``/``scale`` follow running moments updated from each collected rollout. TorchRL's
  ``VecNormV2`` updates per step instead, but costs ~1 ms per batched step here and returns
  NaN for features constant so far (``sqrt(E[x^2] - E[x]^2)`` of a rounding-negative value).
* :class:`DiscountedReturnScaling` divides the reward by the running std of the discounted
  return ``R_t = gamma R_{t-1} + r_t`` (AngoraPy, Stable-Baselines' ``VecNormalize``), which
  no TorchRL transform does: ``VecNorm`` uses the reward's own statistics and centres it.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs.transforms import ObservationNorm, Transform
from torchrl.envs.transforms.utils import _get_reset


class RunningMoments(nn.Module):
    """Count, mean and sum of squared deviations of a stream of ``[..., *shape]`` batches.

    With ``groups=K`` (a pack of K seeds, spec section 12) it keeps K independent sets of
    moments: ``count [K]``, ``mean`` and ``m2 [K, *shape]``, and a batch ``[K, ..., *shape]``
    merges row ``k`` into set ``k`` only.

    The buffers stay on the CPU (they are updated through NumPy views); batches may come
    from any device.
    """

    def __init__(self, shape=(), *, groups: int | None = None):
        super().__init__()
        if groups is not None and (not isinstance(groups, int) or groups < 1):
            raise ValueError(f"groups must be an integer >= 1 or None, got {groups!r}")
        self.shape = torch.Size(shape)
        self.groups = groups
        lead = () if groups is None else (groups,)
        self.register_buffer("count", torch.zeros(lead, dtype=torch.float64))
        self.register_buffer("mean", torch.zeros((*lead, *self.shape), dtype=torch.float64))
        self.register_buffer("m2", torch.zeros((*lead, *self.shape), dtype=torch.float64))

    def update(self, batch: torch.Tensor | np.ndarray) -> None:
        """Merge a batch (leading dims pooled, per group) into the moments: exact, order-independent.

        ``count' = c + n``, ``mean' = mean + delta n / count'``,
        ``M2' = M2 + M2_batch + delta^2 c n / count'`` with ``delta = mean_batch - mean``.
        """
        if isinstance(batch, torch.Tensor):
            batch = batch.detach().cpu().numpy()
        batch = np.asarray(batch, dtype=np.float64)
        if self.groups is None:
            x, axis = batch.reshape(-1, *self.shape), 0
        else:
            if batch.shape[:1] != (self.groups,):
                raise ValueError(
                    f"a batch of {self.groups} groups must lead with them, got {batch.shape}"
                )
            x, axis = batch.reshape(self.groups, -1, *self.shape), 1
        n = x.shape[axis]
        if n == 0:
            return
        count, mean, m2 = self.count.numpy(), self.mean.numpy(), self.m2.numpy()  # views
        mean_b = x.mean(axis)
        m2_b = ((x - np.expand_dims(mean_b, axis)) ** 2).sum(axis)
        delta = mean_b - mean
        total = count + n
        # Per group, the counts broadcast over the feature dims (no-op without groups).
        c, t = (a.reshape(a.shape + (1,) * len(self.shape)) for a in (count, total))
        m2 += m2_b + delta**2 * c * n / t
        mean += delta * n / t
        count[...] = total

    def std(self, eps: float) -> torch.Tensor:
        """``sqrt(Var + eps)`` (population variance); 1 until two samples have been seen
        (per group)."""
        count, m2 = self.count.numpy(), self.m2.numpy()
        if self.groups is None:
            if count < 2:
                return torch.ones(self.shape, dtype=torch.float64)
            return torch.as_tensor(np.sqrt(m2 / count + eps))
        count = count.reshape(count.shape + (1,) * len(self.shape))
        with np.errstate(divide="ignore", invalid="ignore"):
            std = np.sqrt(m2 / count + eps)
        return torch.as_tensor(np.where(count < 2, 1.0, std))


class RunningObservationNorm(ObservationNorm):
    """``(x - mean) / sqrt(var + eps)`` with the running moments of the inputs seen so far.

    ``update_every_step=False`` (ours): call :meth:`update` with a rollout's raw inputs after
    collecting it, so the map changes between rollouts, never within one. ``True`` (the
    thesis' AngoraPy): every step's new inputs are merged before they are normalised, and
    with ``raw_reset`` an episode's first input is passed on unnormalised, as AngoraPy's
    normaliser (applied to steps only) left it. ``frozen`` stops every update (evaluation).
    Starts as the identity.

    Args:
        shape: feature shape of ``in_keys[0]``.

    Keyword Args:
        in_keys / out_keys: as for ``ObservationNorm``.
        eps: added to the variance. Defaults to ``1e-8``.
        update_every_step (bool): merge at every step. Defaults to ``False``.
        raw_reset (bool): leave reset inputs unnormalised. Defaults to ``False``.
        groups (int, optional): a pack of K seeds on a ``[K, N]`` env: K normalisers, row
            ``k`` of every batch normalised and merged by its own (``loc``, ``scale``:
            ``[K, 1, *shape]``).
    """

    def __init__(
        self,
        shape,
        *,
        in_keys,
        out_keys=None,
        eps: float = 1e-8,
        update_every_step: bool = False,
        raw_reset: bool = False,
        groups: int | None = None,
    ):
        lead = () if groups is None else (groups, 1)
        super().__init__(
            loc=torch.zeros(*lead, *shape),
            scale=torch.ones(*lead, *shape),
            in_keys=in_keys,
            out_keys=out_keys,
            standard_normal=True,
        )
        self.eps = eps
        self.update_every_step = update_every_step
        self.raw_reset = raw_reset
        self.frozen = False
        self.moments = RunningMoments(shape, groups=groups)

    def update(self, raw: torch.Tensor) -> None:
        """Merge ``raw [..., *shape]`` into the moments and refresh ``loc``/``scale``."""
        self.moments.update(raw)
        self.loc.copy_(self.moments.mean.to(self.loc.dtype).view_as(self.loc))
        self.scale.copy_(self.moments.std(self.eps).to(self.scale.dtype).view_as(self.scale))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.update_every_step and not self.frozen:
            self.update(next_tensordict.get(self.in_keys[0]))
        return super()._step(tensordict, next_tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        tensordict_reset = super()._reset(tensordict, tensordict_reset)
        if self.raw_reset:
            raw = tensordict_reset.get(self.in_keys[0])
            out = tensordict_reset.get(self.out_keys[0])
            reset = _get_reset("_reset", tensordict)  # all copies at a full reset
            reset = reset.expand(raw.shape[:-1]) if reset.numel() == 1 else reset
            reset = reset.reshape(*raw.shape[:-1], 1)
            tensordict_reset.set(self.out_keys[0], torch.where(reset, raw.to(out.dtype), out))
        return tensordict_reset

    def copy_stats_from(self, other: RunningObservationNorm) -> None:
        """Adopt another normaliser's moments and map (the evaluation env follows training's)."""
        self.load_state_dict(other.state_dict())


class DiscountedReturnScaling(Transform):
    """``r' = clip(r / sqrt(Var[R] + eps), -clip, clip)`` with ``R`` the per-copy discounted return.

    ``Var[R]`` pools every copy and step seen; ``R`` is reset with its copy. ``frozen=True``
    stops the statistics.

    Args:
        gamma: discount of the return. Defaults to ``0.99``.

    Keyword Args:
        clip: bound of the scaled reward. Defaults to ``10``.
        eps: added to the variance. Defaults to ``1e-8``.
        in_keys: reward key(s); defaults to ``["reward"]``, scaled in place.
        groups (int, optional): a pack of K seeds on a ``[K, N]`` env: ``Var[R]`` per row.
    """

    def __init__(
        self,
        gamma: float = 0.99,
        *,
        clip: float = 10.0,
        eps: float = 1e-8,
        in_keys=None,
        groups: int | None = None,
    ):
        if not 0 <= gamma <= 1 or not clip > 0 or not eps > 0:
            raise ValueError("need 0 <= gamma <= 1, clip > 0, eps > 0")
        in_keys = ["reward"] if in_keys is None else list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=in_keys)
        self.gamma, self.clip, self.eps = float(gamma), float(clip), float(eps)
        self.frozen = False
        self.groups = groups
        self.moments = RunningMoments((), groups=groups)
        self.register_buffer("returns", torch.zeros(0, dtype=torch.float64))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # The running returns take the env's batch shape at the first reset: adopt the saved one.
        saved = state_dict.get(prefix + "returns")
        if saved is not None and saved.shape != self.returns.shape:
            self.returns = torch.zeros_like(saved)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        shape = (*tensordict_reset.batch_size, 1)
        if self.returns.shape != shape:
            self.returns = torch.zeros(shape, dtype=torch.float64)
        else:
            reset = _get_reset("_reset", tensordict).reshape(shape)
            self.returns = torch.where(reset, torch.zeros_like(self.returns), self.returns)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        key = self.in_keys[0]
        reward = next_tensordict.get(key)
        if self.returns.shape != reward.shape:
            self.returns = torch.zeros(reward.shape, dtype=torch.float64)
        returns = self.returns.numpy()  # a view: updated in place
        returns *= self.gamma
        returns += reward.detach().cpu().numpy()
        if not self.frozen:
            self.moments.update(returns)
        std = self.moments.std(self.eps)
        if self.groups is not None:  # one std per row of the [K, N, 1] reward
            std = std.reshape(-1, *(1,) * (reward.ndim - 1))
        next_tensordict.set(key, (reward / std).clamp(-self.clip, self.clip).to(reward.dtype))

        done = next_tensordict.get("done", None)
        if done is not None:
            returns[done.reshape(returns.shape).cpu().numpy()] = 0.0
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "DiscountedReturnScaling is stateful over time: use it inside a TransformedEnv"
        )
