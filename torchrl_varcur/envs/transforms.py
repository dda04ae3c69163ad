"""Reward scaling by the running standard deviation of the discounted return (AngoraPy, spec section 7).

TorchRL's ``VecNorm`` normalises the reward by the reward's own statistics and subtracts its
mean; PPO implementations (AngoraPy, Stable-Baselines' ``VecNormalize``) instead divide the
reward, uncentred, by the running std of the discounted return ``R_t = gamma R_{t-1} + r_t``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset


class DiscountedReturnScaling(Transform):
    """``r' = clip(r / sqrt(Var[R] + eps), -clip, clip)`` with ``R`` the per-copy discounted return.

    ``Var[R]`` is a running (Welford/Chan) variance over every copy and step seen; ``R`` is
    reset with its copy. ``frozen=True`` stops the statistics (evaluation). The statistics
    and the running returns live in buffers, so ``state_dict()`` checkpoints them.

    Args:
        gamma: discount of the return. Defaults to ``0.99``.

    Keyword Args:
        clip: bound of the scaled reward. Defaults to ``10``.
        eps: added to the variance. Defaults to ``1e-8``.
        in_keys: reward key(s); defaults to ``["reward"]``, scaled in place.

    Examples:
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> env = TransformedEnv(GymEnv("Pendulum-v1"), DiscountedReturnScaling(0.99))  # doctest: +SKIP
    """

    def __init__(self, gamma: float = 0.99, *, clip: float = 10.0, eps: float = 1e-8, in_keys=None):
        if not 0 <= gamma <= 1 or not clip > 0 or not eps > 0:
            raise ValueError("need 0 <= gamma <= 1, clip > 0, eps > 0")
        in_keys = ["reward"] if in_keys is None else list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=in_keys)
        self.gamma, self.clip, self.eps = float(gamma), float(clip), float(eps)
        self.frozen = False
        self.register_buffer("returns", torch.zeros(0, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("m2", torch.zeros((), dtype=torch.float64))

    @property
    def std(self) -> torch.Tensor:
        """Running std of the discounted return (1 before any data)."""
        if self.count < 2:
            return torch.ones((), dtype=torch.float64)
        return (self.m2 / self.count + self.eps).sqrt()

    def _update(self, batch: torch.Tensor) -> None:
        # Chan et al.'s parallel update of (count, mean, M2) with a batch of returns.
        n = batch.numel()
        mean_b = batch.mean()
        m2_b = ((batch - mean_b) ** 2).sum()
        delta = mean_b - self.mean
        total = self.count + n
        self.mean += delta * n / total
        self.m2 += m2_b + delta**2 * self.count * n / total
        self.count.fill_(total)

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
        self.returns = self.gamma * self.returns + reward.double()
        if not self.frozen:
            self._update(self.returns)
        scaled = (reward.double() / self.std).clamp(-self.clip, self.clip).to(reward.dtype)
        next_tensordict.set(key, scaled)
        done = next_tensordict.get("done", None)
        if done is not None:
            self.returns = torch.where(
                done.reshape(self.returns.shape), torch.zeros_like(self.returns), self.returns
            )
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "DiscountedReturnScaling is stateful over time: use it inside a TransformedEnv"
        )
