"""The variance step around TorchRL's advantage estimator: one owner for its fixed order.

:class:`WithVarianceSignal` is what ``ClipPPOVarianceLoss.make_value_estimator`` installs
as ``loss.value_estimator``: TorchRL's own estimator (``GAE`` by default) with the variance
signal computed where each form needs it. The trainer, the examples and a user's TorchRL
script all call it the way they would call ``GAE``, once per rollout (or once per epoch, as
TorchRL's PPO scripts do: everything it writes is recomputed from the rollout's own entries).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, fields

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms.rnd import RunningMeanStd

from torchrl_varcur.objectives.variants import BonusNorm, Placement
from torchrl_varcur.variance.functional import standardize


def check_td_error_norm(td_error_norm, signal) -> BonusNorm:
    """``td_error_norm`` parsed (``none`` or ``running_std``); ``running_std`` needs a signal
    that regresses on the TD error (TD variance)."""
    norm = BonusNorm.parse(td_error_norm, "td_error_norm")
    if norm == BonusNorm.running_std and not getattr(signal, "needs_td_error", False):
        raise ValueError(
            "td_error_norm normalises the TD error that TD variance (tdv, tdvad) regresses on; "
            f"signal {type(signal).__name__ if signal is not None else None} reads none"
        )
    return norm


class WithVarianceSignal(TensorDictModuleBase):
    """TorchRL's advantage estimator with the variance step, in the one order every form needs.

    1. ``truncation_as_termination`` (as-run): GAE and the signal see ``("next",
       "terminated")`` equal to ``("next", "done")``, so that they treat a time limit as the
       end of the episode, as the thesis code did (the rollout's own flags are left alone);
    2. ``placement="reward"``: ``sigma_hat`` from the extrinsic reward (kept under
       ``("next", "reward_extrinsic")``), then ``r' = r + c3 * sigma_hat``;
    3. the advantage estimator (``advantage``, ``value_target``), then, with
       ``standardize_exclude_dims``, the advantage z-scored over the batch dimensions not
       listed (``(0,)`` on a ``[N, T]`` rollout: per worker, as AngoraPy did);
    4. other placements: ``sigma_hat`` on the reward the loss sees;
    5. for a signal that reads it (TD variance), the critic's TD error
       ``delta = r + gamma (1 - terminated) V(s') - V(s)`` from the values and reward GAE
       used, written to ``"td_error"``, and the signal's targets computed from it.

    With ``bonus_norm="running_std"``, ``sigma_hat`` is divided by its running standard
    deviation (TorchRL's ``RunningMeanStd``, merged once per rollout, in the state dict) as
    soon as it is computed; the raw signal stays under ``"variance_bonus_raw"``, which marks
    the rollout as merged (later calls on it only divide). Call it on the rollout, as the
    trainer and TorchRL's scripts do: a loss left to estimate on a minibatch works on a
    copy, which merges on every call.

    With ``placement="reward"`` the TD error is that of the shaped reward GAE used (the
    critic's own), so TD variance estimates the variance of the shaped return.

    Args:
        advantage_estimator: a TorchRL value estimator, e.g. ``GAE(...)``.
        signal: the variance signal's module (e.g. ``TrueVarianceEstimator()``), or None
            (``variance_estimator=``, its name before, is accepted for one release).

    Keyword Args:
        placement (str): ``"advantage"``, ``"reward"`` or ``"objective"``.
        variance_coeff (float): c3, for ``placement="reward"``.
        truncation_as_termination (bool): as-run time limits. Defaults to ``False``.
        standardize_exclude_dims (tuple of int, optional): z-score the advantage over every
            dimension but these (TorchRL's ``normalize_advantage_exclude_dims`` sense).
            Defaults to ``None`` (the advantage estimator's result as it is).
        bonus_norm (str): ``"none"`` (default) or ``"running_std"``.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.modules import MLP, ValueOperator
        >>> from torchrl.objectives.value import GAE
        >>> from torchrl_varcur.variance import TrueVarianceEstimator
        >>> critic = ValueOperator(MLP(3, 1, num_cells=[8]), in_keys=["observation"])
        >>> estimator = WithVarianceSignal(
        ...     GAE(gamma=0.99, lmbda=0.95, value_network=critic), TrueVarianceEstimator()
        ... )
        >>> done = torch.zeros(2, 5, 1, dtype=torch.bool)
        >>> rollout = TensorDict({"observation": torch.randn(2, 5, 3), "next": {
        ...     "observation": torch.randn(2, 5, 3), "reward": torch.randn(2, 5, 1),
        ...     "done": done, "terminated": done}}, [2, 5])
        >>> sorted(k for k in estimator(rollout).keys() if isinstance(k, str))
        ['advantage', 'next', 'observation', 'state_value', 'value_target', 'variance_bonus']
    """

    @dataclass
    class _AcceptedKeys:
        """Keys of the variance step: ``variance_bonus`` (written), ``reward_extrinsic``
        (under ``"next"``, written with ``placement="reward"``), ``td_error`` (for signals
        that read it), ``variance_bonus_raw`` (with ``bonus_norm``). The advantage
        estimator's own keys are set through :meth:`set_keys` too."""

        variance_bonus: NestedKey = "variance_bonus"
        reward_extrinsic: NestedKey = "reward_extrinsic"
        td_error: NestedKey = "td_error"
        td_error_raw: NestedKey = "td_error_raw"
        variance_bonus_raw: NestedKey = "variance_bonus_raw"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        advantage_estimator: TensorDictModuleBase,
        signal: TensorDictModuleBase | None = None,
        *,
        placement: str = "advantage",
        variance_coeff: float = 0.0,
        truncation_as_termination: bool = False,
        standardize_exclude_dims: tuple[int, ...] | None = None,
        bonus_norm: str = "none",
        td_error_norm: str = "none",
        variance_estimator: TensorDictModuleBase | None = None,
    ):
        super().__init__()
        if variance_estimator is not None:
            warnings.warn(
                "WithVarianceSignal(variance_estimator=...) is now signal=...",
                DeprecationWarning,
                stacklevel=2,
            )
            signal = variance_estimator
        if standardize_exclude_dims is not None and getattr(
            advantage_estimator, "average_gae", False
        ):
            raise ValueError(
                "standardize_exclude_dims z-scores the advantage itself: build the advantage "
                "estimator with average_gae=False"
            )
        self.standardize_exclude_dims = (
            None if standardize_exclude_dims is None else tuple(standardize_exclude_dims)
        )
        if isinstance(advantage_estimator, WithVarianceSignal):
            raise TypeError("advantage_estimator is already a WithVarianceSignal")
        self.advantage_estimator = advantage_estimator
        # A reference, not a submodule: the loss owns the signal module and its network,
        # so their parameters and state appear once in the loss's state_dict.
        self.__dict__["signal"] = signal
        self.placement = Placement.parse(placement, "placement")
        self.variance_coeff = float(variance_coeff)
        self.truncation_as_termination = bool(truncation_as_termination)
        self.bonus_norm = BonusNorm.parse(bonus_norm, "bonus_norm")
        # The running statistics of sigma_hat: a buffer of this module, so in the loss's
        # state_dict and every checkpoint.
        self.bonus_rms = RunningMeanStd(shape=()) if self.bonus_norm == "running_std" else None
        # TD variance's meta-reward in the units of its running mean square: J's targets are
        # then O(1 / (1 - (gamma lambda)^2)) whatever the reward's scale.
        self.td_error_norm = check_td_error_norm(td_error_norm, signal)
        self.td_rms = RunningMeanStd(shape=()) if self.td_error_norm == "running_std" else None
        self._own_keys = self._AcceptedKeys()
        self._wire_signal()

    def _wire_signal(self) -> None:
        signal = self.signal
        if signal is None:
            return
        inner = self.advantage_estimator.tensor_keys
        reward = self._own_keys.reward_extrinsic if self.placement == "reward" else inner.reward
        keys = {
            "reward": reward,
            "done": inner.done,
            "terminated": inner.terminated,
            "variance_bonus": self._own_keys.variance_bonus,
        }
        if signal.needs_td_error:
            keys["td_error"] = self._own_keys.td_error
        signal.set_keys(**keys)

    @property
    def variance_estimator(self):
        """The signal module under its name before ``signal`` (kept for one release)."""
        warnings.warn(
            "WithVarianceSignal.variance_estimator is now .signal", DeprecationWarning, stacklevel=2
        )
        return self.signal

    @property
    def tensor_keys(self):
        """The advantage estimator's keys (``advantage``, ``reward``, ``done``, ...)."""
        return self.advantage_estimator.tensor_keys

    @property
    def variance_keys(self) -> _AcceptedKeys:
        """The keys of the variance step itself."""
        return self._own_keys

    def set_keys(self, **kwargs) -> None:
        """Set keys of the variance step and of the advantage estimator (TorchRL's ``set_keys``)."""
        own = {f.name for f in fields(self._AcceptedKeys)}
        for key in own & kwargs.keys():
            setattr(self._own_keys, key, kwargs.pop(key))
        if kwargs:
            self.advantage_estimator.set_keys(**kwargs)
        self._wire_signal()

    @property
    def value_network(self):
        return self.advantage_estimator.value_network

    @property
    def in_keys(self) -> list:
        keys = list(self.advantage_estimator.in_keys)
        if self.signal is not None:
            own = self._own_keys  # written here before the signal reads them
            written = {own.td_error, ("next", own.reward_extrinsic)}
            keys += [k for k in self.signal.in_keys if k not in keys + [*written]]
        return keys

    @property
    def out_keys(self) -> list:
        keys = list(self.advantage_estimator.out_keys)
        if self.signal is not None:
            keys += list(self.signal.out_keys)
            if self.placement == "reward":
                keys.append(("next", self._own_keys.reward_extrinsic))
            if self.signal.needs_td_error:
                keys.append(self._own_keys.td_error)
            if self.bonus_rms is not None:
                keys.append(self._own_keys.variance_bonus_raw)
            if self.td_rms is not None:
                keys.append(self._own_keys.td_error_raw)
        return keys

    def __getattr__(self, name: str):
        # Hyperparameters and helpers of the wrapped estimator (gamma, lmbda, average_gae, ...).
        try:
            return super().__getattr__(name)
        except AttributeError:
            modules = self.__dict__.get("_modules", {})
            if "advantage_estimator" in modules:
                return getattr(modules["advantage_estimator"], name)
            raise

    @torch.no_grad()
    def forward(
        self,
        tensordict: TensorDictBase,
        *,
        params: TensorDictBase | None = None,
        target_params: TensorDictBase | None = None,
        time_dim: int | None = None,
    ) -> TensorDictBase:
        """Writes ``advantage``, ``value_target`` and ``variance_bonus`` (and the signal's
        targets) into ``tensordict``, in the order above; ``time_dim`` as for GAE."""
        keys = self.tensor_keys
        signal = self.signal
        if (
            signal is not None
            and ("next", keys.terminated) not in tensordict.keys(True)
            and not self.truncation_as_termination
        ):
            # The signals' segments and targets tell a time limit from a termination; GAE
            # would read ``done`` for both, silently. Without a signal this is GAE's call,
            # as for TorchRL's own losses.
            raise KeyError(
                f"the rollout has no {('next', keys.terminated)!r}, which the variance signal "
                "needs (a time limit is not a termination): give the env's terminated flags "
                "(or set_keys(terminated=...))"
            )
        rollout = tensordict
        if self.truncation_as_termination:
            # As-run: the thesis code let TimeLimit truncation end episodes as terminal. A
            # shallow copy sees that; the caller's rollout keeps its flags.
            tensordict = rollout.clone(False)
            tensordict.set(("next", keys.terminated), tensordict.get(("next", keys.done)).clone())
        inner_kwargs = {"params": params, "target_params": target_params}
        if time_dim is not None:
            inner_kwargs["time_dim"] = time_dim
        if signal is not None and self.placement == "reward":
            extrinsic_key = ("next", self._own_keys.reward_extrinsic)
            extrinsic = tensordict.get(extrinsic_key, None)
            if extrinsic is None:  # first call on this rollout; later calls reshape from it
                extrinsic = tensordict.get(("next", keys.reward))
                tensordict.set(extrinsic_key, extrinsic)
            self._signal(tensordict, time_dim)  # sigma_hat from the extrinsic reward
            bonus = tensordict.get(self._own_keys.variance_bonus).to(extrinsic.dtype)
            tensordict.set(("next", keys.reward), extrinsic + self.variance_coeff * bonus)
        self.advantage_estimator(tensordict, **inner_kwargs)
        if self.standardize_exclude_dims is not None:
            advantage = tensordict.get(keys.advantage)
            tensordict.set(
                keys.advantage, standardize(advantage, exclude_dims=self.standardize_exclude_dims)
            )
        if signal is not None and signal.needs_td_error:
            tensordict.set(self._own_keys.td_error, self._scaled_td_error(tensordict))
        if signal is not None and (self.placement != "reward" or signal.needs_td_error):
            # sigma_hat on the reward the loss sees (and the targets that need GAE's values;
            # with reward placement the signal itself is the one the reward was shaped with).
            self._signal(tensordict, time_dim)
        if tensordict is not rollout:
            rollout.update(tensordict.exclude(("next", keys.terminated)))
        return rollout

    def _signal(self, tensordict: TensorDictBase, time_dim) -> None:
        self.signal(tensordict, time_dim=time_dim)
        if self.bonus_rms is None:
            return
        keys = self._own_keys
        raw = tensordict.get(keys.variance_bonus)
        if keys.variance_bonus_raw not in tensordict.keys(True):
            # The first call on this rollout merges it; later calls (once per epoch in
            # TorchRL's scripts, or the reward placement's second pass) only divide.
            self.bonus_rms.update(raw)
        tensordict.set(keys.variance_bonus_raw, raw)
        std = self.bonus_rms.var.clamp_min(1e-8).sqrt().to(raw.dtype)
        tensordict.set(keys.variance_bonus, raw / std)

    def _scaled_td_error(self, tensordict: TensorDictBase) -> torch.Tensor:
        delta = self.td_error(tensordict)
        if self.td_rms is None:
            return delta
        keys = self._own_keys
        if keys.td_error_raw not in tensordict.keys(True):
            self.td_rms.update(delta.pow(2))  # merged once per rollout, as bonus_norm
        tensordict.set(keys.td_error_raw, delta)
        return delta / self.td_rms.mean.clamp_min(1e-8).sqrt().to(delta.dtype)

    def td_error(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``delta_t = r_t + gamma (1 - terminated_t) V(s_{t+1}) - V(s_t)`` from the reward,
        flags and values the advantage estimator used (it writes ``value`` and
        ``("next", value)``)."""
        keys = self.tensor_keys
        value = tensordict.get(keys.value, None)
        next_value = tensordict.get(("next", keys.value), None)
        if value is None or next_value is None:
            raise KeyError(
                f"the TD error needs {keys.value!r} and {('next', keys.value)!r}, which the "
                f"advantage estimator ({type(self.advantage_estimator).__name__}) did not write"
            )
        if getattr(self.advantage_estimator, "auto_reset_env", False):
            raise ValueError(
                "the TD error of an auto-reset env (auto_reset_env=True) is not implemented: "
                "its next values belong to the next episode"
            )
        reward = tensordict.get(("next", keys.reward))
        live = (~tensordict.get(("next", keys.terminated)).bool()).to(value.dtype)
        gamma = torch.as_tensor(self.advantage_estimator.gamma, dtype=value.dtype)
        steps = tensordict.get(keys.steps_to_next_obs, None)
        if steps is not None:  # multi-step transitions, as GAE discounts them
            gamma = gamma ** steps.view_as(reward)
        return reward + gamma * live * next_value - value

    def value_estimate(self, tensordict, *args, **kwargs):
        """The advantage estimator's ``value_estimate`` (no variance step)."""
        return self.advantage_estimator.value_estimate(tensordict, *args, **kwargs)


def __getattr__(name: str):  # the names before issue 19's renames, for one release
    from torchrl_varcur._deprecated import renamed

    return renamed(__name__, name)
