"""``ClipPPOVarianceLoss``: TorchRL's ``ClipPPOLoss`` with the reward-variance term (spec sections 4-5).

This is where the variance term enters PPO. Everything else — surrogate, clipping, critic
loss, entropy, keys, reductions, call styles — is ``ClipPPOLoss``'s own. Per ``placement``:

* ``advantage``: ``A' = A + c3 * sigma_hat * factor`` replaces ``A`` in the clipped surrogate;
* ``reward``: ``r' = r + c3 * sigma_hat`` before the advantage is estimated;
* ``objective``: ``loss_variance = sign * c3 * mean(sigma_hat * factor)``, as the thesis did
  (``sign = -1``: eq. 6 maximises the term; ``+1``: the thesis code's sign). ``sigma_hat`` is
  data, so this term has no gradient: it changes the reported loss only.

``sigma_hat`` itself comes from the loss's value estimator
(:class:`~torchrl_varcur.objectives.value.WithVarianceSignal`, installed by
:meth:`ClipPPOVarianceLoss.make_value_estimator`), once per rollout, like the advantage.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules.distributions.utils import has_analytic_entropy
from torchrl.objectives import ClipPPOLoss

from torchrl_varcur.checks import check_coefficient, check_number
from torchrl_varcur.objectives.value import WithVarianceSignal, check_td_error_norm
from torchrl_varcur.objectives.variants import (
    KAPPA,
    THESIS_C3,
    BonusNorm,
    Division,
    NetworkLossScale,
    Placement,
    Signal,
    VarianceSpec,
    check_placement,
    check_sign,
    get_form,
    get_variant,
    realise,
)
from torchrl_varcur.variance.estimators import (
    AbsoluteRewardBonus,
    PooledVarianceEstimator,
    TDVarianceEstimator,
    TrueVarianceEstimator,
    UniformNoiseBonus,
    VarianceSignal,
)
from torchrl_varcur.variance.functional import away_from_zero, variance_term
from torchrl_varcur.variance.network import make_variance_network
from torchrl_varcur.variance.rnd import RNDBonus

PLACEMENTS = tuple(p.value for p in Placement)
DIAGNOSTICS = (
    "variance_bonus_mean",
    "variance_bonus_std",
    "variance_term_mean",
    "division_clamped_frac",
)


class ClipPPOVarianceLoss(ClipPPOLoss):
    """Clipped PPO with a reward-variance bonus ``sigma_hat`` (thesis eq. 6 and 12).

    A drop-in for ``ClipPPOLoss``: the same arguments, defaults, keys, reductions and call
    styles. Without a ``signal`` it uses a ``variance_bonus`` the batch carries
    (sigma_hat computed elsewhere, at ``variance_coeff`` and ``placement``), and computes
    exactly what ``ClipPPOLoss`` does for a batch without one.

    Args:
        actor_network, critic_network: as for ``ClipPPOLoss``.

    Keyword Args:
        signal (VarianceSignal, optional): the variance signal's module, which computes
            sigma_hat (the ``variance_bonus`` entry), e.g.
            :class:`~torchrl_varcur.variance.TrueVarianceEstimator`. It runs inside
            ``loss.value_estimator``, once per rollout. (``variance_estimator=``, its name
            before, is accepted for one release.)
        variance_coeff (float): c3 >= 0. Defaults to ``0.06``.
        placement (str): ``"advantage"`` (default), ``"reward"`` or ``"objective"``.
        division (str): ``"none"``, ``"signed"``, ``"abs"`` or ``"signed_batch_mean"`` (eq. 12).
        eps (float): division guard, ``|A| >= eps``. Defaults to ``0.1``.
        objective_sign (float): sign of ``loss_variance`` under ``placement="objective"``:
            ``-1`` (eq. 6, default) or ``+1`` (the thesis code).
        network_loss_scale (str): ``"none"`` or ``"c3"`` (as-run: ``c3 * L``, divided by the
            minibatch mean advantage when a division is set).
        truncation_as_termination (bool): the value estimator treats time limits as
            terminal (as-run). Defaults to ``False``.
        bonus_norm (str): ``"none"`` (default) or ``"running_std"``: the value estimator
            divides ``sigma_hat`` by its running std (spec section 10).
        td_error_norm (str): ``"none"`` (default) or ``"running_std"`` (TD variance only):
            the TD error TD variance regresses on is divided by its running root mean
            square, so that J's targets do not grow with the reward's squared scale (an
            unnormalised reward: use it with ``bonus_norm="running_std"``).
        **kwargs: ``ClipPPOLoss``'s own arguments.

    Returns (``forward``): everything ``ClipPPOLoss`` returns, plus ``loss_variance`` (shaped
    like the other ``loss_*`` under every ``reduction``), ``loss_variance_net`` (when the
    signal has a network) and, with a signal, the diagnostics ``variance_bonus_mean``,
    ``variance_bonus_std``, ``variance_term_mean`` (``c3 * mean(sigma_hat * factor)``) and
    ``division_clamped_frac``. Sum the ``loss_*`` entries, as for any TorchRL loss.

    Examples:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(torch.nn.Sequential(MLP(3, 4, num_cells=[8]),
        ...         NormalParamExtractor()), in_keys=["observation"], out_keys=["loc", "scale"]),
        ...     in_keys=["loc", "scale"], distribution_class=TanhNormal, return_log_prob=True)
        >>> critic = ValueOperator(MLP(3, 1, num_cells=[8]), in_keys=["observation"])
        >>> loss = ClipPPOVarianceLoss.from_variant("evad", actor, critic)
        >>> loss.make_value_estimator(gamma=0.99, lmbda=0.95)  # doctest: +ELLIPSIS
        ClipPPOVarianceLoss(...)
        >>> done = torch.zeros(2, 5, 1, dtype=torch.bool)
        >>> rollout = TensorDict({"observation": torch.randn(2, 5, 3), "next": {
        ...     "observation": torch.randn(2, 5, 3), "reward": torch.randn(2, 5, 1),
        ...     "done": done, "terminated": done}}, [2, 5], names=[None, "time"])
        >>> with torch.no_grad():
        ...     _ = actor(rollout)
        ...     _ = loss.value_estimator(rollout)  # GAE and sigma_hat, once per rollout
        >>> out = loss(rollout.reshape(-1))        # any minibatch of it
        >>> total = sum(v for k, v in out.items() if k.startswith("loss_"))
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_critic', 'loss_entropy', 'loss_objective', 'loss_variance', 'loss_variance_net']
    """

    @dataclass
    class _AcceptedKeys(ClipPPOLoss._AcceptedKeys):
        """``ClipPPOLoss``'s keys plus ``variance_bonus`` and ``reward_extrinsic``."""

        variance_bonus: NestedKey = "variance_bonus"
        reward_extrinsic: NestedKey = "reward_extrinsic"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        actor_network=None,
        critic_network=None,
        *,
        signal: VarianceSignal | None = None,
        variance_coeff: float = THESIS_C3,
        placement: str = "advantage",
        division: str = "none",
        eps: float = 0.1,
        objective_sign: float = -1.0,
        network_loss_scale: str = "none",
        truncation_as_termination: bool = False,
        bonus_norm: str = "none",
        td_error_norm: str = "none",
        variance_estimator: VarianceSignal | None = None,
        **kwargs,
    ):
        if variance_estimator is not None:
            warnings.warn(
                "ClipPPOVarianceLoss(variance_estimator=...) is now signal=...",
                DeprecationWarning,
                stacklevel=2,
            )
            if signal is not None:
                raise TypeError("give signal= or variance_estimator= (its old name), not both")
            signal = variance_estimator
        check_coefficient(variance_coeff, "variance_coeff (c3)")
        bonus_norm = BonusNorm.parse(bonus_norm, "bonus_norm")
        placement = Placement.parse(placement, "placement")
        division = Division.parse(division, "division")
        check_placement(placement, division)
        check_number(eps, "eps", low=0, strict_low=True)
        check_sign(objective_sign, "objective_sign")
        network_loss_scale = NetworkLossScale.parse(network_loss_scale, "network_loss_scale")
        if signal is not None and not isinstance(signal, nn.Module):
            raise TypeError("signal must be a TensorDict module (nn.Module)")
        super().__init__(actor_network, critic_network, **kwargs)
        if isinstance(signal, RNDBonus) and self.reduction != "mean":
            raise ValueError(
                f"RND's predictor loss is RNDLoss's masked mean: it needs reduction='mean' "
                f"(got {self.reduction!r})"
            )
        self.signal = signal
        # Checkpoints written before the rename hold the signal's state as variance_estimator.*
        self._register_load_state_dict_pre_hook(_renamed_signal_keys)
        self.variance_coeff = float(variance_coeff)
        self.placement = placement.value
        self.division = division.value
        self.eps = float(eps)
        self.objective_sign = float(objective_sign)
        self.network_loss_scale = network_loss_scale.value
        self.truncation_as_termination = bool(truncation_as_termination)
        self.bonus_norm = bonus_norm.value
        self.td_error_norm = check_td_error_norm(td_error_norm, signal).value
        self._forward_value_estimator_keys()
        self._in_keys = None  # recomputed with this loss's own attributes set

    @property
    def variance_estimator(self) -> VarianceSignal | None:
        """The signal module under its name before ``signal`` (kept for one release)."""
        warnings.warn(
            "loss.variance_estimator is now loss.signal", DeprecationWarning, stacklevel=2
        )
        return self.signal

    @property
    def variance_network(self) -> nn.Module | None:
        """The signal's own network, trained by ``loss_variance_net`` (None without one)."""
        signal = self.signal
        return None if signal is None else signal.network

    # ---- construction from the variant table -----------------------------------------
    @classmethod
    def from_variant(
        cls,
        name: str,
        actor_network=None,
        critic_network=None,
        *,
        form: str = "effective",
        **kwargs,
    ) -> ClipPPOVarianceLoss:
        """The loss for a named variant of spec section 6 in ``form`` ``effective`` (default),
        ``paper`` or ``thesis_as_run``.

        What each variant sets (c2 = entropy, c3 = variance; kappa = 0.99 for all):

        ================  =====  =====  ========  ========
        variant           c2     c3     signal    division
        ================  =====  =====  ========  ========
        original          0      –      –         –
        original_entropy  0.01   –      –         –
        absolute          0      0.06   absolute  none
        noise             0      0.06   noise     none
        tv                0      0.06   tv        none
        tvad              0      0.06   tv        signed
        tvad_abs          0      0.06   tv        abs
        ev                0      0.06   ev        none
        evad              0      0.06   ev        signed
        evad_abs          0      0.06   ev        abs
        tdv               0      0.06   tdv       none
        tdvad             0      0.06   tdv       signed
        rnd               0      0.06*  rnd       none
        ================  =====  =====  ========  ========

        ``*`` RND's coefficient is ``c_int`` (``r' = r + c_int r_int``; its intrinsic reward
        enters the reward in the effective form). ``tdv``/``rnd`` need
        ``form="effective"`` or ``"paper"``; ``rnd`` needs ``rnd_loss`` (see
        :func:`~torchrl_varcur.variance.rnd.make_rnd`).

        ``realise(get_variant(name), get_form(form))`` shows what a form changes (placement,
        division, targets). Keyword arguments are :meth:`from_spec`'s; the caller's
        ``ClipPPOLoss`` arguments (``entropy_coeff``, ``entropy_bonus``, ...) win over the
        variant's.
        """
        return cls.from_spec(
            realise(get_variant(name), get_form(form)), actor_network, critic_network, **kwargs
        )

    @classmethod
    def from_spec(
        cls,
        spec: VarianceSpec,
        actor_network=None,
        critic_network=None,
        *,
        lmbda: float = 0.95,
        kappa: float = KAPPA,
        seed: int = 0,
        variance_network: TensorDictModuleBase | None = None,
        in_features: int | None = None,
        num_cells=(64, 64),
        gamma: float = 0.99,
        rnd_loss=None,
        **kwargs,
    ) -> ClipPPOVarianceLoss:
        """The loss for a realised :class:`~torchrl_varcur.objectives.variants.VarianceSpec`.

        ``lmbda`` and ``kappa`` set the trace decay ``kappa * lmbda`` of the estimators
        (``gamma`` and ``lmbda`` TD variance's meta-discount; both then follow the value
        estimator); ``seed`` seeds the Noise variant's generator and the variance network's
        weights. Without ``variance_network``, EV and TD variance build a ``num_cells`` tanh
        network (:func:`~torchrl_varcur.variance.make_variance_network`) on the critic's
        input keys, of size ``in_features`` (read from the critic's first ``nn.Linear`` if
        not given). RND takes ``rnd_loss``, TorchRL's ``RNDLoss`` sharing its networks with
        the env's ``RNDTransform``. ``kwargs`` are constructor arguments and win over the
        spec's.
        """
        actor_network = kwargs.pop("actor", actor_network)
        critic_network = kwargs.pop("critic", critic_network)
        if "variance_estimator" in kwargs:  # its name before signal=: the caller's wins
            warnings.warn(
                "from_spec/from_variant(variance_estimator=...) is now signal=...",
                DeprecationWarning,
                stacklevel=3,
            )
            kwargs["signal"] = kwargs.pop("variance_estimator")
        estimator = None
        if spec.signal is not None:
            if spec.signal in (Signal.ev, Signal.tdv) and variance_network is None:
                if critic_network is None:
                    raise ValueError(
                        f"signal {spec.signal} needs a critic_network or a variance_network"
                    )
                variance_network = make_variance_network(
                    list(critic_network.in_keys),
                    in_features if in_features is not None else input_features(critic_network),
                    num_cells=num_cells,
                    seed=seed,
                    out_keys=("return_variance",)
                    if spec.signal == Signal.tdv
                    else ("var_pred", "count_pred"),
                )
            estimator = make_signal(
                spec.signal,
                kappa=kappa,
                lmbda=lmbda,
                gamma=gamma,
                tv_trace=spec.tv_trace,
                ev_targets=spec.ev_targets.value,
                network_loss=spec.network_loss.value,
                seed=seed,
                variance_network=variance_network,
                rnd_loss=rnd_loss,
            )
        defaults = {
            "signal": estimator,
            "variance_coeff": spec.variance_coeff,
            "placement": spec.placement.value,
            "division": spec.division.value,
            "network_loss_scale": spec.network_loss_scale.value,
            "truncation_as_termination": spec.truncation_as_termination,
            "objective_sign": spec.objective_sign,
            "bonus_norm": spec.bonus_norm.value,
            "entropy_coeff": spec.entropy_coeff,
        }
        return cls(actor_network, critic_network, **{**defaults, **kwargs})

    # ---- the value estimator: GAE with the variance step -------------------------------
    def make_value_estimator(
        self, value_type=None, *, standardize_exclude_dims=None, **hyperparams
    ):
        """``ClipPPOLoss.make_value_estimator`` (GAE by default), wrapped in the variance step.

        ``loss.value_estimator(rollout)`` then writes ``advantage``, ``value_target`` and
        ``variance_bonus`` in the order every form needs
        (:class:`~torchrl_varcur.objectives.value.WithVarianceSignal`, which also takes
        ``standardize_exclude_dims``: the advantage z-scored per worker or per seed).
        """
        if isinstance(value_type, WithVarianceSignal):
            value_type = value_type.advantage_estimator
        super().make_value_estimator(value_type, **hyperparams)
        # The caller's float if given: the estimator keeps lambda as a float32 buffer, whose
        # last bits would move kappa * lambda (and every traced signal) off the float's.
        lmbda = hyperparams.get("lmbda", getattr(self._value_estimator, "lmbda", None))
        gamma = hyperparams.get("gamma", getattr(self._value_estimator, "gamma", None))
        if self.signal is not None:
            # The signals' trace decay is kappa * lambda (TD variance's meta-discount
            # (gamma lambda)^2): they follow the estimator's lambda and gamma.
            if lmbda is not None:
                self.signal.follow_lmbda(float(lmbda))
            if gamma is not None:
                self.signal.follow_gamma(float(gamma))
        self._value_estimator = WithVarianceSignal(
            self._value_estimator,
            self.signal,
            placement=self.placement,
            variance_coeff=self.variance_coeff,
            truncation_as_termination=self.truncation_as_termination,
            standardize_exclude_dims=standardize_exclude_dims,
            bonus_norm=self.bonus_norm,
            td_error_norm=self.td_error_norm,
        )
        self._forward_value_estimator_keys()
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        keys = self.tensor_keys
        estimator = getattr(self, "_value_estimator", None)
        if isinstance(estimator, WithVarianceSignal):
            estimator.set_keys(
                variance_bonus=keys.variance_bonus, reward_extrinsic=keys.reward_extrinsic
            )
        elif getattr(self, "signal", None) is not None:
            self.signal.set_keys(variance_bonus=keys.variance_bonus)
        super()._forward_value_estimator_keys(**kwargs)

    def _set_in_keys(self):
        super()._set_in_keys()
        keys = self.tensor_keys
        extra = [keys.advantage, keys.value_target]
        if self.clip_value is not None:
            extra.append(keys.value)
        signal = getattr(self, "signal", None)
        if signal is not None:
            extra.append(keys.variance_bonus)
            # Everything the signal reads and writes, but the TD error: only the value
            # estimator uses it (for the targets), never a minibatch.
            td_error = getattr(signal.tensor_keys, "td_error", None)
            extra += [
                k for k in signal.in_keys + signal.out_keys if k not in extra and k != td_error
            ]
            if self.placement == "reward":
                extra.append(("next", keys.reward_extrinsic))
        elif getattr(self, "variance_coeff", 0.0) > 0 and getattr(self, "placement", "") in (
            "advantage",
            "objective",
        ):
            # No signal module, a strength, a placement where a carried sigma_hat acts: the
            # loss reads one if the batch has it (td.select(*loss.in_keys) keeps it).
            extra.append(keys.variance_bonus)
        self._in_keys = list(dict.fromkeys([*self._in_keys, *extra]))

    @property
    def out_keys(self):
        if self._out_keys is None:
            keys = list(super().out_keys) + ["loss_variance"]
            if self.variance_network is not None:
                keys.append("loss_variance_net")
            if self.signal is not None:
                keys += list(DIAGNOSTICS)
            self._out_keys = keys
        return self._out_keys

    @out_keys.setter
    def out_keys(self, values):
        self._out_keys = values

    # ---- the variance term where it meets the advantage --------------------------------
    def _maybe_normalize_advantage(self, advantage, tensordict, *, update_norm):
        # ClipPPOLoss's one extension point where the surrogate's advantage is final (after
        # its optional z-scoring or ValueNorm scaling): no public route gives the same
        # gradients with those options on, since ClipPPOLoss transforms whatever advantage
        # it reads. The override is stateless; tests pin it against ClipPPOLoss.
        advantage = super()._maybe_normalize_advantage(
            advantage, tensordict, update_norm=update_norm
        )
        bonus = tensordict.get(self.tensor_keys.variance_bonus, None)
        if self.placement != "advantage" or bonus is None:
            return advantage
        return advantage + self.variance_coeff * self._term(bonus, advantage)[0]

    def _term(self, bonus: torch.Tensor, advantage: torch.Tensor):
        return variance_term(bonus, advantage, self.division, self.eps)

    def _bonus(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        keys = self.tensor_keys
        bonus = tensordict.get(keys.variance_bonus, None)
        if self.signal is None:
            # A loss read its inputs from the tensordict: a bonus computed elsewhere is used.
            return None if bonus is None else bonus.detach()
        if bonus is None:
            raise KeyError(
                f"{keys.variance_bonus!r} is missing while the advantage is given: compute "
                "both with loss.value_estimator(rollout), once per rollout before minibatching "
                "(it runs GAE and the variance signal)"
            )
        if self.placement == "reward" and ("next", keys.reward_extrinsic) not in tensordict.keys(
            True
        ):
            raise KeyError(
                "placement='reward' with an advantage computed elsewhere: the reward was not "
                "shaped; compute the advantage with loss.value_estimator(rollout)"
            )
        return bonus.detach()

    #: In a pack of seeds (spec section 12) ClipPPOLoss's check of the analytic entropy's
    #: finiteness is data-dependent control flow under ``torch.vmap``, and one check for all
    #: seeds in the batched loss; with this set, the analytic entropy is used as it is (a
    #: non-finite one then stops the seed as any non-finite loss term does, where
    #: ClipPPOLoss would fall back to a Monte-Carlo estimate).
    analytic_entropy_unchecked: bool = False

    def _get_entropy(self, dist, adv_shape):
        if self.analytic_entropy_unchecked and has_analytic_entropy(dist):
            return dist.entropy().unsqueeze(-1)
        return super()._get_entropy(dist, adv_shape)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``ClipPPOLoss``'s terms with the variance term placed as configured."""
        tensordict = tensordict.clone(False)
        keys = self.tensor_keys
        computed = tensordict.get(keys.advantage, None) is None
        names = tensordict.names if tensordict.batch_dims else []
        if (
            computed
            and self.signal is not None
            and tensordict.batch_dims < 2
            and ("time" not in names)
        ):
            # GAE would run along a shuffled minibatch, silently, and so would the signals
            # that do not run along time (absolute, noise).
            raise ValueError(
                f"this batch (size {list(tensordict.batch_size)}) has no advantage and no "
                "'time' dimension: a shuffled minibatch? Compute the advantage and the "
                "variance signal on the rollout first, once per rollout, with "
                "loss.value_estimator(rollout)"
            )
        if computed:  # as ClipPPOLoss does, but here, so that sigma_hat lands in this copy
            self.value_estimator(
                tensordict,
                params=self._cached_critic_network_params_detached,
                target_params=self.target_critic_network_params,
            )
        bonus = self._bonus(tensordict)
        with torch.no_grad():
            # The advantage the surrogate sees; ClipPPOLoss would update a ValueNorm here
            # when it computed the advantage itself, so this call does.
            advantage = ClipPPOLoss._maybe_normalize_advantage(
                self, tensordict.get(keys.advantage), tensordict, update_norm=computed
            )
        out = super().forward(tensordict)
        loss_variance = torch.zeros_like(advantage)
        if bonus is not None:
            out.set("variance_bonus_mean", bonus.mean())
            out.set("variance_bonus_std", bonus.std() if bonus.numel() > 1 else bonus.sum() * 0)
            if self.placement == "reward":
                out.set("variance_term_mean", self.variance_coeff * bonus.mean())
                out.set("division_clamped_frac", torch.zeros((), device=bonus.device))
            else:
                term, clamped = self._term(bonus, advantage)
                out.set("variance_term_mean", self.variance_coeff * term.mean())
                out.set("division_clamped_frac", clamped)
                if self.placement == "objective":
                    # A number computed from data: no gradient reaches any parameter.
                    loss_variance = self.objective_sign * self.variance_coeff * term
        out.set("loss_variance", self._reduce_loss(loss_variance, tensordict).squeeze(-1))
        if self.variance_network is not None:
            net_loss = self.signal.network_loss(tensordict)
            if self.network_loss_scale == "c3":
                net_loss = self.variance_coeff * net_loss
                if self.division != "none":
                    net_loss = net_loss / away_from_zero(advantage.mean(), self.eps)
            out.set("loss_variance_net", self._reduce_loss(net_loss, tensordict).squeeze(-1))
        return out


def _renamed_signal_keys(state_dict, prefix, *args, **kwargs) -> None:
    # The signal's module was registered as "variance_estimator" before it was "signal".
    old = f"{prefix}variance_estimator."
    for key in [k for k in state_dict if k.startswith(old)]:
        state_dict[f"{prefix}signal." + key[len(old) :]] = state_dict.pop(key)


def input_features(module: nn.Module) -> int:
    """``in_features`` of the first ``nn.Linear`` in ``module`` (its input size)."""
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            if not isinstance(layer.weight, nn.parameter.UninitializedParameter):
                return layer.in_features
            break  # a lazy first layer: its size is not known yet
    raise ValueError(
        f"cannot read the input size of {type(module).__name__}: pass in_features= or "
        "variance_network="
    )


def make_signal(
    signal: str | None,
    *,
    kappa: float = KAPPA,
    lmbda: float = 0.95,
    gamma: float = 0.99,
    tv_trace: bool = False,
    ev_targets: str = "remaining",
    network_loss: str = "mse",
    seed: int = 0,
    variance_network: TensorDictModuleBase | None = None,
    rnd_loss=None,
) -> VarianceSignal | None:
    """The signal module for a signal name (``absolute``, ``noise``, ``tv``, ``ev``, ``tdv``,
    ``rnd``, or None).

    The traced signals (EV, as-run TV) decay by ``kappa * lmbda``, TD variance by
    ``(gamma lmbda)^2``; they follow the value estimator they are installed with
    (``follow_lmbda``, ``follow_gamma``).
    """
    if signal is None:
        return None
    signal = Signal.parse(signal, "signal")
    if signal == Signal.absolute:
        return AbsoluteRewardBonus()
    if signal == Signal.noise:
        return UniformNoiseBonus(seed=seed)
    if signal == Signal.tv:
        return TrueVarianceEstimator(kappa=kappa if tv_trace else None, lmbda=lmbda)
    if signal == Signal.rnd:
        if rnd_loss is None:
            raise ValueError(
                "RND needs rnd_loss: the RNDLoss of torchrl_varcur.variance.rnd.make_rnd, whose "
                "RNDTransform goes into the training env"
            )
        return RNDBonus(rnd_loss)
    if variance_network is None:
        raise ValueError(f"signal {signal} needs a variance_network")
    if signal == Signal.tdv:
        return TDVarianceEstimator(variance_network, gamma=gamma, lmbda=lmbda)
    return PooledVarianceEstimator(
        variance_network,
        kappa=kappa,
        lmbda=lmbda,
        targets=ev_targets,
        network_loss=network_loss,
    )


def __getattr__(name: str):  # the names before issue 19's renames, for one release
    from torchrl_varcur._deprecated import renamed

    return renamed(__name__, name)
