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

    The buffers stay on the CPU (they are updated through NumPy views); batches may come
    from any device.
    """

    def __init__(self, shape=()):
        super().__init__()
        self.shape = torch.Size(shape)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(self.shape, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(self.shape, dtype=torch.float64))

    def update(self, batch: torch.Tensor | np.ndarray) -> None:
        """Merge a batch (leading dims pooled) into the moments: exact, order-independent.

        ``count' = c + n``, ``mean' = mean + delta n / count'``,
        ``M2' = M2 + M2_batch + delta^2 c n / count'`` with ``delta = mean_batch - mean``.
        """
        if isinstance(batch, torch.Tensor):
            batch = batch.detach().cpu().numpy()
        x = np.asarray(batch, dtype=np.float64).reshape(-1, *self.shape)
        n = x.shape[0]
        if n == 0:
            return
        count, mean, m2 = self.count.numpy(), self.mean.numpy(), self.m2.numpy()  # views
        mean_b = x.mean(0)
        m2_b = ((x - mean_b) ** 2).sum(0)
        delta = mean_b - mean
        total = count + n
        m2 += m2_b + delta**2 * count * n / total
        mean += delta * n / total
        count[...] = total

    def std(self, eps: float) -> torch.Tensor:
        """``sqrt(Var + eps)`` (population variance); 1 until two samples have been seen."""
        if self.count.numpy() < 2:
            return torch.ones(self.shape, dtype=torch.float64)
        return torch.as_tensor(np.sqrt(self.m2.numpy() / self.count.numpy() + eps))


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
    ):
        super().__init__(
            loc=torch.zeros(shape),
            scale=torch.ones(shape),
            in_keys=in_keys,
            out_keys=out_keys,
            standard_normal=True,
        )
        self.eps = eps
        self.update_every_step = update_every_step
        self.raw_reset = raw_reset
        self.frozen = False
        self.moments = RunningMoments(shape)

    def update(self, raw: torch.Tensor) -> None:
        """Merge ``raw [..., *shape]`` into the moments and refresh ``loc``/``scale``."""
        self.moments.update(raw)
        self.loc.copy_(self.moments.mean.to(self.loc.dtype))
        self.scale.copy_(self.moments.std(self.eps).to(self.scale.dtype))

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
    """

    def __init__(self, gamma: float = 0.99, *, clip: float = 10.0, eps: float = 1e-8, in_keys=None):
        if not 0 <= gamma <= 1 or not clip > 0 or not eps > 0:
            raise ValueError("need 0 <= gamma <= 1, clip > 0, eps > 0")
        in_keys = ["reward"] if in_keys is None else list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=in_keys)
        self.gamma, self.clip, self.eps = float(gamma), float(clip), float(eps)
        self.frozen = False
        self.moments = RunningMoments(())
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
        next_tensordict.set(
            key, (reward / self.moments.std(self.eps)).clamp(-self.clip, self.clip).to(reward.dtype)
        )

        done = next_tensordict.get("done", None)
        if done is not None:
            returns[done.reshape(returns.shape).cpu().numpy()] = 0.0
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "DiscountedReturnScaling is stateful over time: use it inside a TransformedEnv"
        )
