"""``ClipPPOVarianceLoss``: TorchRL's ``ClipPPOLoss`` with the reward-variance term (spec sections 4-5).

This is where the variance term enters PPO. Everything else — surrogate, clipping, critic
loss, entropy, keys, value estimator — is ``ClipPPOLoss``'s own: the subclass hooks into
the one place where the advantage is final (``_maybe_normalize_advantage``, after the
optional z-scoring) and, per ``placement``:

* ``advantage``: ``A' = A + c3 * sigma_hat * factor`` replaces ``A`` in the clipped surrogate;
* ``reward``: ``r' = r + c3 * sigma_hat`` before the advantage is estimated;
* ``objective``: ``loss_variance = -c3 * mean(sigma_hat * factor)``, as the thesis did.
  ``sigma_hat`` is data, so this term has no gradient: it changes the reported loss only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.objectives import ClipPPOLoss

from torchrl_varcur.objectives.variants import Form, Variant, get_form, get_variant, realise
from torchrl_varcur.variance.estimators import (
    AbsoluteRewardBonus,
    PooledVarianceEstimator,
    TrueVarianceEstimator,
    UniformNoiseBonus,
)
from torchrl_varcur.variance.functional import DIVISIONS, away_from_zero, variance_term
from torchrl_varcur.variance.network import make_variance_network

PLACEMENTS = ("advantage", "reward", "objective")
NETWORK_LOSS_SCALES = ("none", "c3")
EXTRINSIC_REWARD = "reward_extrinsic"


class ClipPPOVarianceLoss(ClipPPOLoss):
    """Clipped PPO with a reward-variance bonus ``sigma_hat`` (thesis eq. 6 and 12).

    Args:
        actor_network, critic_network: as for ``ClipPPOLoss``.

    Keyword Args:
        variance_coeff (float): c3 >= 0. Defaults to ``0.06``.
        placement (str): ``"advantage"`` (default), ``"reward"`` or ``"objective"``.
        division (str): ``"none"``, ``"signed"``, ``"abs"`` or ``"signed_batch_mean"`` (eq. 12).
        eps (float): division guard, ``|A| >= eps``. Defaults to ``0.1``.
        estimator (TensorDictModuleBase, optional): writes ``"variance_bonus"`` when the input
            lacks it (e.g. :class:`~torchrl_varcur.variance.TrueVarianceEstimator`). Like GAE,
            it needs the rollout's time dimension: run it once per rollout, before minibatching.
        variance_network (TensorDictModuleBase, optional): Estimated Variance network, trained
            by ``loss_variance_net``; defaults to a :class:`PooledVarianceEstimator`'s own.
        network_loss_scale (str): ``"none"`` or ``"c3"`` (as-run: ``c3 * L``, divided by the
            minibatch mean advantage when a division is set).
        **clip_ppo_kwargs: passed to ``ClipPPOLoss``.

    Returns (``forward``): everything ``ClipPPOLoss`` returns, plus ``loss_variance``,
    ``loss_variance_net`` (with a variance network), ``variance_bonus_mean``,
    ``variance_bonus_std``, ``variance_term_mean`` (``c3 * mean(sigma_hat * factor)``) and
    ``division_clamped_frac``.

    Examples:
        >>> loss = ClipPPOVarianceLoss.from_variant("evad", actor, critic)  # doctest: +SKIP
        >>> gae(rollout); loss.estimator(rollout)                           # doctest: +SKIP
        >>> sum(v for k, v in loss(minibatch).items() if k.startswith("loss_"))  # doctest: +SKIP
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """``ClipPPOLoss``'s keys plus ``variance_bonus``, ``variance_target``, ``count_target``."""

        variance_bonus: NestedKey = "variance_bonus"
        variance_target: NestedKey = "variance_target"
        count_target: NestedKey = "count_target"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor_network,
        critic_network,
        *,
        variance_coeff: float = 0.06,
        placement: str = "advantage",
        division: str = "none",
        eps: float = 0.1,
        estimator: TensorDictModuleBase | None = None,
        variance_network: TensorDictModuleBase | None = None,
        network_loss_scale: str = "none",
        **clip_ppo_kwargs,
    ):
        if not (
            isinstance(variance_coeff, (int, float))
            and math.isfinite(variance_coeff)
            and variance_coeff >= 0
        ):
            raise ValueError(
                f"variance_coeff (c3) must be a finite number >= 0, got {variance_coeff!r}"
            )
        if placement not in PLACEMENTS:
            raise ValueError(f"placement must be one of {PLACEMENTS}, got {placement!r}")
        if division not in DIVISIONS:
            raise ValueError(f"division must be one of {DIVISIONS}, got {division!r}")
        if placement == "reward" and division != "none":
            raise ValueError(
                "placement='reward' adds c3 * sigma_hat to the reward before GAE: no advantage to divide by"
            )
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps!r}")
        if network_loss_scale not in NETWORK_LOSS_SCALES:
            raise ValueError(
                f"network_loss_scale must be one of {NETWORK_LOSS_SCALES}, got {network_loss_scale!r}"
            )
        super().__init__(actor_network, critic_network, **clip_ppo_kwargs)
        self.variance_coeff = float(variance_coeff)
        self.placement = placement
        self.division = division
        self.eps = float(eps)
        self.network_loss_scale = network_loss_scale
        self.estimator = estimator
        if variance_network is None and isinstance(estimator, PooledVarianceEstimator):
            variance_network = estimator.variance_network
        self.variance_network = variance_network
        self._last = {}

    # ---- construction from the variant table -----------------------------------------
    @classmethod
    def from_variant(
        cls,
        name: str,
        actor_network,
        critic_network,
        *,
        form: str = "effective",
        lmbda: float = 0.95,
        kappa: float = 0.99,
        seed: int = 0,
        variance_network: TensorDictModuleBase | None = None,
        **overrides,
    ) -> ClipPPOVarianceLoss:
        """The loss for a named variant of spec section 6, in ``form`` ``effective`` (default),
        ``paper`` or ``thesis_as_run``; ``overrides`` replace any constructor argument.

        ``lmbda`` and ``kappa`` set the trace decay ``kappa * lmbda`` of the estimators;
        ``seed`` seeds the Noise variant's generator. Without ``variance_network``, the EV
        variants build a 64-64 tanh network on the critic's input keys.
        """
        return cls.from_spec(
            get_variant(name),
            get_form(form),
            actor_network,
            critic_network,
            lmbda=lmbda,
            kappa=kappa,
            seed=seed,
            variance_network=variance_network,
            **overrides,
        )

    @classmethod
    def from_spec(
        cls,
        variant: Variant,
        form: Form,
        actor_network,
        critic_network,
        *,
        lmbda: float = 0.95,
        kappa: float = 0.99,
        seed: int = 0,
        variance_network: TensorDictModuleBase | None = None,
        **overrides,
    ) -> ClipPPOVarianceLoss:
        """The loss for a :class:`Variant` row realised in a :class:`Form` (see ``from_variant``)."""
        variant = realise(variant, form)
        estimator = make_estimator(
            variant.signal,
            trace_decay=kappa * lmbda,
            tv_trace=form.tv_trace_decay == "kappa_lmbda",
            count_target=form.count_target,
            truncation_as_termination=form.truncation_as_termination,
            seed=seed,
            variance_network=variance_network,
            network_in_keys=critic_network.in_keys,
        )
        kwargs = {
            "variance_coeff": variant.variance_coeff,
            "placement": form.placement,
            "division": variant.division,
            "estimator": estimator,
            "network_loss_scale": form.network_loss_scale,
            "entropy_bonus": variant.entropy_coeff > 0,
            "entropy_coeff": variant.entropy_coeff,
        }
        kwargs.update(overrides)
        return cls(actor_network, critic_network, **kwargs)

    def minibatch_keys(self) -> list[NestedKey]:
        """The entries :meth:`forward` reads once the advantage is in the rollout.

        Selecting them before indexing minibatches (``rollout.select(*keys, strict=False)``)
        leaves the loss unchanged and saves copying the rollout's other entries each time.
        """
        keys = self.tensor_keys
        wanted = [
            *self.actor_network.in_keys,
            *self.critic_network.in_keys,
            keys.action,
            keys.sample_log_prob,
            keys.advantage,
            keys.value_target,
            keys.value,
            keys.variance_bonus,
            keys.variance_target,
            keys.count_target,
            ("next", EXTRINSIC_REWARD),
        ]
        if self.variance_network is not None:
            wanted += self.variance_network.in_keys
        return list(dict.fromkeys(wanted))

    # ---- the hook: the advantage as the surrogate sees it ----------------------------
    def _maybe_normalize_advantage(self, advantage, tensordict, *, update_norm):
        advantage = super()._maybe_normalize_advantage(
            advantage, tensordict, update_norm=update_norm
        )
        self._last = {"advantage_mean": advantage.detach().mean()}
        bonus = tensordict.get(self.tensor_keys.variance_bonus, None)
        if bonus is None or self.placement == "reward":
            return advantage
        term, clamped = variance_term(bonus, advantage, self.division, self.eps)
        self._last.update(term=term, clamped=clamped)
        if self.placement == "advantage":
            return advantage + self.variance_coeff * term
        return advantage

    def shape_reward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``placement="reward"``: ``r' = r + c3 * sigma_hat`` in place, before GAE.

        Keeps the extrinsic reward under ``("next", "reward_extrinsic")``; ``sigma_hat`` must
        already be in ``tensordict`` (computed from the extrinsic reward).
        """
        keys = self.tensor_keys
        reward_key = ("next", keys.reward)
        if ("next", EXTRINSIC_REWARD) in tensordict.keys(True):
            raise RuntimeError("the reward of this tensordict has already been shaped")
        reward = tensordict.get(reward_key)
        tensordict.set(("next", EXTRINSIC_REWARD), reward)
        bonus = tensordict.get(keys.variance_bonus).to(reward.dtype)
        tensordict.set(reward_key, reward + self.variance_coeff * bonus)
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``ClipPPOLoss``'s terms with the variance term placed as configured."""
        tensordict = tensordict.clone(False)
        keys = self.tensor_keys
        has_bonus = keys.variance_bonus in tensordict.keys(True)
        if not has_bonus and self.estimator is not None:
            self.estimator(tensordict)
            has_bonus = True
        if has_bonus and self.placement == "reward":
            if keys.advantage not in tensordict.keys(True):
                self.shape_reward(tensordict)
            elif ("next", EXTRINSIC_REWARD) not in tensordict.keys(True):
                raise RuntimeError(
                    "placement='reward' with a precomputed advantage: call loss.shape_reward(rollout) before GAE"
                )
        self._last = {}
        out = super().forward(tensordict)
        zero = torch.zeros((), device=out.device)
        loss_variance = zero
        term = self._last.get("term")
        if has_bonus:
            bonus = tensordict.get(keys.variance_bonus).detach()
            out.set("variance_bonus_mean", bonus.mean())
            out.set("variance_bonus_std", bonus.std() if bonus.numel() > 1 else zero)
        if term is not None:
            term_mean = self.variance_coeff * term.mean()
            out.set("variance_term_mean", term_mean)
            out.set("division_clamped_frac", self._last["clamped"])
            if self.placement == "objective":
                # A number computed from data: no gradient reaches any parameter.
                loss_variance = -term_mean
        out.set("loss_variance", loss_variance)
        if self.variance_network is not None and keys.variance_target in tensordict.keys(True):
            out.set("loss_variance_net", self._variance_network_loss(tensordict))
        return out

    def _variance_network_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Regression of the EV network: MSE on the variance, MSE on log-counts."""
        keys = self.tensor_keys
        net = self.variance_network
        pred = net(tensordict.select(*net.in_keys).copy())
        var_pred, count_pred = (pred.get(k) for k in net.out_keys[:2])
        var_target = tensordict.get(keys.variance_target).detach()
        count_target = tensordict.get(keys.count_target).detach()
        loss = (var_pred - var_target).pow(2).mean() + (
            count_pred.log() - count_target.clamp_min(1).log()
        ).pow(2).mean()
        if self.network_loss_scale == "c3":
            loss = self.variance_coeff * loss
            if self.division != "none":
                loss = loss / away_from_zero(self._last["advantage_mean"], self.eps)
        return loss


def make_estimator(
    signal: str | None,
    *,
    trace_decay: float = 0.99 * 0.95,
    tv_trace: bool = False,
    count_target: str = "remaining",
    truncation_as_termination: bool = False,
    seed: int = 0,
    variance_network: TensorDictModuleBase | None = None,
    network_in_keys=("observation",),
) -> TensorDictModuleBase | None:
    """The estimator module for a signal name (``absolute``, ``noise``, ``tv``, ``ev``, or None)."""
    if signal is None:
        return None
    if signal == "absolute":
        return AbsoluteRewardBonus()
    if signal == "noise":
        return UniformNoiseBonus(seed=seed)
    if signal == "tv":
        return TrueVarianceEstimator(trace_decay=trace_decay if tv_trace else 0.0)
    if signal == "ev":
        network = variance_network or make_variance_network(list(network_in_keys), seed=seed)
        return PooledVarianceEstimator(
            network,
            trace_decay=trace_decay,
            count_target=count_target,
            truncation_as_termination=truncation_as_termination,
        )
    raise ValueError(f"unknown signal {signal!r}")
