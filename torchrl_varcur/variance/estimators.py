"""TensorDict modules writing the variance signal ``sigma_hat`` to ``"variance_bonus"`` (spec section 3).

Each reads a rollout of batch shape ``[*B, T]`` with TorchRL's keys ``("next", "reward")``,
``("next", "done")`` and ``("next", "terminated")``. Time is the dimension given as
``time_dim``, else the one named ``"time"`` (TorchRL's collectors and ``rollout`` name it),
else the last of two or more batch dimensions. A flat batch with no named time dimension
(a shuffled minibatch) is refused by the signals that need time: their segments would be
runs of unrelated samples.

They run once per rollout, inside the loss's value estimator
(:class:`~torchrl_varcur.objectives.WithVarianceSignal`), next to TorchRL's ``GAE``.
The signal is computed without gradient: it is data, like the advantage.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_varcur.checks import check_number
from torchrl_varcur.variance.functional import (
    discounted_segment_sum,
    pooled_variance,
    remaining_count,
    remaining_count_target,
    remaining_variance_target,
    return_variance_target,
    segment_variance,
)

__all__ = [
    "EV_TARGETS",
    "AbsoluteRewardBonus",
    "PooledVarianceEstimator",
    "TDVarianceEstimator",
    "TrueVarianceEstimator",
    "UniformNoiseBonus",
    "VarianceSignal",
]

EV_TARGETS = ("remaining", "as_run")
NETWORK_LOSSES = ("mse", "clipped_half_mse")


class VarianceSignal(TensorDictModuleBase):
    """Common key contract of the variance signals (TorchRL-style ``set_keys``).

    Keyword Args:
        time_dim (int, optional): batch dimension of time; defaults to the dimension named
            ``"time"`` if any, else the last of two or more batch dimensions.
    """

    #: Whether the signal runs along time (a flat minibatch is then refused).
    needs_time = True
    #: The network a loss trains through :meth:`network_loss` (None: no network).
    network: torch.nn.Module | None = None
    #: Whether the signal reads the value function's TD error (``"td_error"``), which the
    #: value estimator writes after GAE.
    needs_td_error = False

    @dataclass
    class _AcceptedKeys:
        """Configurable keys: ``reward``, ``done``, ``terminated`` (read under ``"next"``),
        ``variance_bonus`` (written)."""

        reward: NestedKey = "reward"
        done: NestedKey = "done"
        terminated: NestedKey = "terminated"
        variance_bonus: NestedKey = "variance_bonus"

    default_keys = _AcceptedKeys

    def __init__(self, *, time_dim: int | None = None):
        super().__init__()
        self._tensor_keys = self._AcceptedKeys()
        self.time_dim = time_dim

    @property
    def tensor_keys(self) -> _AcceptedKeys:
        return self._tensor_keys

    def set_keys(self, **kwargs) -> None:
        """Rename the keys read and written, e.g. ``set_keys(reward="scaled_reward")``."""
        for key, value in kwargs.items():
            if not hasattr(self._tensor_keys, key):
                raise ValueError(f"{key!r} is not an accepted key of {type(self).__name__}")
            setattr(self._tensor_keys, key, value)

    @property
    def in_keys(self) -> list:
        k = self._tensor_keys
        return [("next", k.reward), ("next", k.done), ("next", k.terminated)]

    @property
    def out_keys(self) -> list:
        return [self._tensor_keys.variance_bonus]

    def _feature_time_dim(
        self, tensordict: TensorDictBase, tensor: torch.Tensor, time_dim: int | None = None
    ) -> int:
        # Time dim counted from the end of a [*B, T, *F] tensor.
        names = tensordict.names if tensordict.batch_dims else []
        time_dim = self.time_dim if time_dim is None else time_dim
        if time_dim is not None:
            t = time_dim % tensordict.batch_dims
        elif "time" in names:
            t = list(names).index("time")
        elif tensordict.batch_dims >= 2:
            t = tensordict.batch_dims - 1
        else:
            raise ValueError(
                f"{type(self).__name__} runs along time, but this tensordict of batch size "
                f"{list(tensordict.batch_size)} has no dimension named 'time' (a flat or "
                "shuffled minibatch?): run it on the rollout, before minibatching, or pass "
                "time_dim"
            )
        return t - tensor.ndim

    def _read(self, tensordict: TensorDictBase):
        k = self._tensor_keys
        values = []
        for key in (k.reward, k.done, k.terminated):
            value = tensordict.get(("next", key), None)
            if value is None:
                raise KeyError(
                    f"{type(self).__name__} needs {('next', key)!r} in the rollout "
                    f"(it has {sorted(map(str, tensordict.get('next').keys()))})"
                    if "next" in tensordict.keys()
                    else f"{type(self).__name__} needs the rollout's 'next' entries"
                )
            values.append(value)
        return tuple(values)

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase, *, time_dim: int | None = None) -> TensorDictBase:
        """Writes ``sigma_hat`` (shape of the reward) to ``"variance_bonus"``; ``time_dim``
        (a batch dimension) overrides the module's for this call."""
        reward, done, terminated = self._read(tensordict)
        time_dim = self._feature_time_dim(tensordict, reward, time_dim) if self.needs_time else None
        for key, value in self.signal(tensordict, reward, done, terminated, time_dim).items():
            tensordict.set(key, value)
        return tensordict

    def signal(self, tensordict, reward, done, terminated, time_dim) -> dict:
        raise NotImplementedError

    def _network_in_keys(self) -> list:
        # What the network reads, at s_t and at ("next", ...) s_{t+1}.
        net_in = list(self.network.in_keys)
        return net_in + [("next", k) for k in net_in]

    def _run_network(self, tensordict: TensorDictBase) -> TensorDictBase:
        # The network on a copy of its inputs only (with gradient if enabled).
        return self.network(tensordict.select(*self.network.in_keys).copy())

    def follow_lmbda(self, lmbda: float) -> None:
        """Adopt the value estimator's lambda (a no-op for signals without a trace)."""

    def follow_gamma(self, gamma: float) -> None:
        """Adopt the value estimator's gamma (a no-op for signals that do not discount)."""

    def network_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Per-sample regression loss of :attr:`network` on its targets in ``tensordict``."""
        raise NotImplementedError(f"{type(self).__name__} has no network")


class AbsoluteRewardBonus(VarianceSignal):
    """``sigma_hat_t = |r_t|`` (the thesis' Absolute model).

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"reward": torch.tensor([[-1.0], [2.0]]),
        ...     "done": torch.zeros(2, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(2, 1, dtype=torch.bool)}}, [2])
        >>> AbsoluteRewardBonus()(td)["variance_bonus"].squeeze(-1)
        tensor([1., 2.])
    """

    needs_time = False

    def signal(self, tensordict, reward, done, terminated, time_dim):
        return {self._tensor_keys.variance_bonus: reward.abs()}


class UniformNoiseBonus(VarianceSignal):
    """``sigma_hat_t ~ U(0, 1)`` i.i.d. from a generator of its own (the thesis' Noise model).

    The generator is seeded from ``seed`` and never touches torch's global random stream;
    its state travels in ``state_dict()`` so that a resumed run draws the same noise.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"reward": torch.zeros(3, 1),
        ...     "done": torch.zeros(3, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(3, 1, dtype=torch.bool)}}, [3])
        >>> UniformNoiseBonus(seed=0)(td)["variance_bonus"].shape
        torch.Size([3, 1])
    """

    needs_time = False

    def __init__(self, seed: int = 0, **kwargs):
        super().__init__(**kwargs)
        self.generator = torch.Generator().manual_seed(int(seed))

    def signal(self, tensordict, reward, done, terminated, time_dim):
        noise = torch.rand(reward.shape, generator=self.generator, dtype=reward.dtype)
        return {self._tensor_keys.variance_bonus: noise.to(reward.device)}

    def get_extra_state(self):
        return {"generator": self.generator.get_state()}

    def set_extra_state(self, state) -> None:
        self.generator.set_state(state["generator"])


class _Traced:
    """A ``(kappa lambda)`` trace decay: fixed (``trace_decay``), or ``kappa * lmbda`` with
    ``lmbda`` following the value estimator the signal is installed with."""

    def _init_trace(self, trace_decay, kappa, lmbda) -> None:
        for name, value in (("trace_decay", trace_decay), ("kappa", kappa), ("lmbda", lmbda)):
            if value is not None and not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        if trace_decay is not None and kappa is not None:
            raise ValueError("give trace_decay or kappa (with lmbda), not both")
        self._fixed_decay = None if trace_decay is None else float(trace_decay)
        self.kappa = None if kappa is None else float(kappa)
        self.lmbda = float(lmbda)

    @property
    def trace_decay(self) -> float:
        if self._fixed_decay is not None:
            return self._fixed_decay
        return 0.0 if self.kappa is None else self.kappa * self.lmbda

    def follow_lmbda(self, lmbda: float) -> None:
        """``trace_decay = kappa * lmbda`` from now on (unless a fixed decay was given)."""
        self.lmbda = float(lmbda)


class TrueVarianceEstimator(_Traced, VarianceSignal):
    """True Variance: eq. 9 ``sigma_hat_t = v_t`` (no trace), or as-run
    ``sum_l (kappa lambda)^l v_{t+l}`` over the segment (``kappa`` given, or ``trace_decay``).

    ``v_t`` is the population variance of the rewards still to come in the segment.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"reward": torch.tensor([[1.0], [3.0], [5.0]]),
        ...     "done": torch.zeros(3, 1, dtype=torch.bool),
        ...     "terminated": torch.zeros(3, 1, dtype=torch.bool)}}, [3], names=["time"])
        >>> TrueVarianceEstimator()(td)["variance_bonus"].squeeze(-1)
        tensor([2.6667, 1.0000, 0.0000])
    """

    def __init__(
        self,
        trace_decay: float | None = None,
        *,
        kappa: float | None = None,
        lmbda: float = 0.95,
        **kwargs,
    ):
        super().__init__(**kwargs)
        self._init_trace(trace_decay, kappa, lmbda)

    def signal(self, tensordict, reward, done, terminated, time_dim):
        v = segment_variance(reward, done, time_dim=time_dim)
        if self.trace_decay > 0:
            v = discounted_segment_sum(v, done, self.trace_decay, time_dim=time_dim)
        return {self._tensor_keys.variance_bonus: v}


class PooledVarianceEstimator(_Traced, VarianceSignal):
    """Estimated Variance: eq. 10-11, a value-estimator-style module holding the variance network.

    ``sigma_hat_t = sum_l (kappa lambda)^l pool_{t+l}`` over the segment, with ``pool`` the
    eq. 11 pooling of the segment's remaining-reward variance and the network's
    ``(var_pred, count_pred)`` at ``s_t`` and ``s_{t+1}`` (``(0, 1)`` where the episode ended:
    terminated or truncated). Writes ``"variance_bonus"`` and the network's targets
    ``"variance_target"`` and ``"count_target"`` (spec section 3, revision 2):

    * ``targets="remaining"`` (default): the number of the rewards still to come in the
      episode, and their variance pooled as eq. 11 pools (the within-piece variances of the
      segment and of the prediction after it, weighted by ``n - 1``; the gap between the
      pieces' means is not counted, so at a horizon cut it is below the population variance
      of the remaining rewards); both bootstrap from the predictions after the segment's
      last step only where the rollout's horizon cut the episode, so both have a fixed point;
    * ``targets="as_run"``: the thesis code's ``sigma_hat`` and ``n + N_t + N_t1`` (with
      ``N_t1 = 1`` at every ``done``), which diverge on tasks that end by a time limit.

    :meth:`network_loss` regresses the network on the two targets.

    With ``network_loss="clipped_half_mse"`` (the thesis code), the rollout's predictions
    are kept (``"var_pred_rollout"``, ``"count_pred_rollout"``) and the loss is
    ``0.5 max((p - y)^2, (p_old + clip(p - p_old, +-0.2) - y)^2)`` on the raw variance and
    count, as PPO's clipped value loss.

    Args:
        variance_network: a TensorDict module writing ``"var_pred" >= 0`` and
            ``"count_pred" >= 1`` (see :func:`~torchrl_varcur.variance.network.make_variance_network`).

    Keyword Args:
        kappa, lmbda (float): the trace decay is ``kappa * lmbda`` (0.99 x 0.95 by default),
            ``lmbda`` following the value estimator the loss installs.
        trace_decay (float, optional): a fixed trace decay instead.
        targets (str): ``"remaining"`` (default) or ``"as_run"``.
        network_loss (str): ``"mse"`` (default) or ``"clipped_half_mse"``.
        network_clip (float): the clip of ``clipped_half_mse``. Defaults to ``0.2``.
    """

    @dataclass
    class _AcceptedKeys(VarianceSignal._AcceptedKeys):
        """Adds ``var_pred`` / ``count_pred`` (network outputs) and the two targets."""

        var_pred: NestedKey = "var_pred"
        count_pred: NestedKey = "count_pred"
        variance_target: NestedKey = "variance_target"
        count_target: NestedKey = "count_target"
        var_pred_rollout: NestedKey = "var_pred_rollout"
        count_pred_rollout: NestedKey = "count_pred_rollout"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        variance_network: TensorDictModuleBase,
        *,
        trace_decay: float | None = None,
        kappa: float = 0.99,
        lmbda: float = 0.95,
        targets: str = "remaining",
        network_loss: str = "mse",
        network_clip: float = 0.2,
        **kwargs,
    ):
        if targets not in EV_TARGETS:
            raise ValueError(f"targets must be one of {EV_TARGETS}, got {targets!r}")
        if network_loss not in NETWORK_LOSSES:
            raise ValueError(f"network_loss must be one of {NETWORK_LOSSES}, got {network_loss!r}")
        if not network_clip > 0:
            raise ValueError(f"network_clip must be > 0, got {network_clip!r}")
        super().__init__(**kwargs)
        self._init_trace(trace_decay, None if trace_decay is not None else kappa, lmbda)
        self.variance_network = variance_network
        self.targets = str(targets)
        self.network_loss_type = str(network_loss)
        self.network_clip = float(network_clip)

    @property
    def network(self) -> TensorDictModuleBase:
        return self.variance_network

    @property
    def in_keys(self) -> list:
        return super().in_keys + self._network_in_keys()

    @property
    def out_keys(self) -> list:
        k = self._tensor_keys
        keys = [*super().out_keys, k.variance_target, k.count_target]
        if self.network_loss_type == "clipped_half_mse":
            keys += [k.var_pred_rollout, k.count_pred_rollout]
        return keys

    def predict(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The network's ``(var_pred, count_pred)`` on ``tensordict`` (with gradient if enabled)."""
        k = self._tensor_keys
        out = self._run_network(tensordict)
        return out.get(k.var_pred), out.get(k.count_pred)

    def signal(self, tensordict, reward, done, terminated, time_dim):
        k = self._tensor_keys
        var_t, count_t = self.predict(tensordict)
        var_t1, count_t1 = self.predict(tensordict.get("next"))
        v = segment_variance(reward, done, time_dim=time_dim)
        n = remaining_count(done, time_dim=time_dim).to(reward.dtype)
        pool = pooled_variance(v, n, var_t, count_t, var_t1, count_t1, done)
        sigma = discounted_segment_sum(pool, done, self.trace_decay, time_dim=time_dim)
        if self.targets == "as_run":
            # The thesis code regressed S on sigma_hat and N on n + N_t + N_t1, appending
            # (0, 1) at every done: N_t1 = 1 there.
            var_target = sigma
            count = n + count_t + torch.where(done.bool(), torch.ones_like(count_t1), count_t1)
        else:
            var_target = remaining_variance_target(v, n, var_t1, count_t1, done, time_dim=time_dim)
            count = remaining_count_target(n, count_t1, done, time_dim=time_dim)
        out = {k.variance_bonus: sigma, k.variance_target: var_target, k.count_target: count}
        if self.network_loss_type == "clipped_half_mse" and k.var_pred_rollout not in (
            tensordict.keys()
        ):
            # The clip is anchored at the rollout's predictions: kept when the estimator
            # runs again on the same rollout (TorchRL's scripts recompute every epoch).
            out.update({k.var_pred_rollout: var_t, k.count_pred_rollout: count_t})
        return out

    def network_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``(var_pred - var_target)^2 + (log count_pred - log count_target)^2`` per sample
        (or the clipped form above)."""
        k = self._tensor_keys
        var_pred, count_pred = self.predict(tensordict)
        var_target = tensordict.get(k.variance_target).detach()
        count_target = tensordict.get(k.count_target).detach()
        if self.network_loss_type == "clipped_half_mse":
            return _clipped_half_se(
                var_pred, tensordict.get(k.var_pred_rollout), var_target, self.network_clip
            ) + _clipped_half_se(
                count_pred, tensordict.get(k.count_pred_rollout), count_target, self.network_clip
            )
        return (var_pred - var_target).pow(2) + (
            count_pred.log() - count_target.clamp_min(1).log()
        ).pow(2)


class TDVarianceEstimator(VarianceSignal):
    """TD return variance (Sherstan et al. 2018; spec section 10): ``sigma_hat_t = J(s_t)``.

    ``J(s) >= 0``, a network of its own, estimates ``Var[G^lambda_t | s_t]``: it is a value
    function of the meta-reward ``delta_t^2`` (``delta`` the critic's TD error, which the
    value estimator writes to ``"td_error"`` after GAE) with meta-discount
    ``(gamma lmbda)^2``. Its target (``"variance_target"``) is
    ``sum_l (gamma lmbda)^(2l) delta_{t+l}^2`` over the segment, bootstrapped with
    ``J(s_{e+1})`` where the segment was truncated or cut by the horizon, 0 where it
    terminated (:func:`~torchrl_varcur.variance.functional.return_variance_target`).
    :meth:`network_loss` is ``(J(s) - target)^2``. ``gamma`` and ``lmbda`` follow the value
    estimator the loss installs.

    Args:
        variance_network: a TensorDict module writing ``"return_variance" >= 0`` (see
            :func:`~torchrl_varcur.variance.network.make_variance_network` with
            ``out_keys=("return_variance",)``).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl_varcur.variance import make_variance_network
        >>> net = make_variance_network(["observation"], 3, out_keys=["return_variance"], seed=0)
        >>> done = torch.zeros(4, 1, dtype=torch.bool)
        >>> td = TensorDict({"observation": torch.randn(4, 3), "td_error": torch.ones(4, 1),
        ...     "next": {"observation": torch.randn(4, 3), "reward": torch.zeros(4, 1),
        ...     "done": done, "terminated": done}}, [4], names=["time"])
        >>> out = TDVarianceEstimator(net, gamma=0.5, lmbda=1.0)(td)
        >>> bool((out["variance_bonus"] >= 0).all()), out["variance_target"].shape
        (True, torch.Size([4, 1]))
    """

    needs_td_error = True

    @dataclass
    class _AcceptedKeys(VarianceSignal._AcceptedKeys):
        """Adds ``td_error`` (read), ``return_variance`` (network output), ``variance_target``."""

        td_error: NestedKey = "td_error"
        return_variance: NestedKey = "return_variance"
        variance_target: NestedKey = "variance_target"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        variance_network: TensorDictModuleBase,
        *,
        gamma: float = 0.99,
        lmbda: float = 0.95,
        **kwargs,
    ):
        for name, value in (("gamma", gamma), ("lmbda", lmbda)):
            _check_unit(value, name)
        super().__init__(**kwargs)
        self.variance_network = variance_network
        self.gamma = float(gamma)
        self.lmbda = float(lmbda)

    @property
    def network(self) -> TensorDictModuleBase:
        return self.variance_network

    @property
    def meta_discount(self) -> float:
        """``(gamma lmbda)^2``."""
        return (self.gamma * self.lmbda) ** 2

    def follow_lmbda(self, lmbda: float) -> None:
        _check_unit(lmbda, "lmbda")
        self.lmbda = float(lmbda)

    def follow_gamma(self, gamma: float) -> None:
        _check_unit(gamma, "gamma")
        self.gamma = float(gamma)

    @property
    def in_keys(self) -> list:
        net_in = list(self.variance_network.in_keys)
        return (
            super().in_keys + [self._tensor_keys.td_error] + net_in + [("next", k) for k in net_in]
        )

    @property
    def out_keys(self) -> list:
        return [*super().out_keys, self._tensor_keys.variance_target]

    def predict(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``J(s)`` on ``tensordict`` (with gradient if enabled)."""
        return self._run_network(tensordict).get(self._tensor_keys.return_variance)

    def signal(self, tensordict, reward, done, terminated, time_dim):
        k = self._tensor_keys
        out = {k.variance_bonus: self.predict(tensordict)}
        delta = tensordict.get(k.td_error, None)
        if delta is not None:  # the target once the critic's TD error is known (after GAE)
            next_j = self.predict(tensordict.get("next"))
            out[k.variance_target] = return_variance_target(
                delta.pow(2), next_j, done, terminated, self.meta_discount, time_dim=time_dim
            )
        return out

    def network_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``(J(s) - target)^2`` per sample."""
        target = tensordict.get(self._tensor_keys.variance_target).detach()
        return (self.predict(tensordict) - target).pow(2)


def _check_unit(value, name: str) -> None:
    check_number(value, name, low=0, high=1)


def _clipped_half_se(pred, old, target, clip: float) -> torch.Tensor:
    """PPO's clipped value loss: ``0.5 max((p - y)^2, (old + clip(p - old) - y)^2)``."""
    clipped = old + (pred - old).clamp(-clip, clip)
    return 0.5 * torch.maximum((pred - target).pow(2), (clipped - target).pow(2))


def __getattr__(name: str):  # the names before issue 19's renames, for one release
    from torchrl_varcur._deprecated import renamed

    return renamed(__name__, name)
