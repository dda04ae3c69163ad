"""The thesis' variants (spec section 6), the three forms they come in (spec section 1), and
what a variant realised in a form computes.

The dataclasses are the schema: the config layer registers :class:`Variant` and
:class:`Form` in Hydra's ``ConfigStore`` from the tables below
(:func:`torchrl_varcur.trainers.schema.register_configs`: ``variant=evad``,
``form=thesis_as_run``), their typed fields reject unknown choices when the config is
composed, and their constructors check meaning (coefficients, combinations). This module
needs neither Hydra nor torch. :func:`realise` gives the :class:`VarianceSpec` that a
loss is built from and that every run writes down.

Forms:

* ``effective`` (default): the term reaches the policy gradient through the advantage;
* ``paper``: the equations as printed (eq. 6: the term added to the objective);
* ``thesis_as_run``: what the thesis code computed (objective placement with its sign,
  minibatch-mean division, discounted True Variance, the diverging EV targets, the
  network's clipped loss scaled by c3, TimeLimit truncation treated as termination).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from enum import Enum

from torchrl_varcur.checks import check_coefficient  # noqa: F401 (re-exported)


class Choice(str, Enum):
    """A config choice: compares equal to its string value and prints as it."""

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

    @classmethod
    def parse(cls, value, what: str):
        """``value`` as a member (from a member or its string), or a ValueError naming ``what``."""
        try:
            return cls(value)
        except ValueError:
            raise ValueError(
                f"unknown {what} {value!r}; valid choices: {[c.value for c in cls]}"
            ) from None


class Signal(Choice):
    """Where sigma_hat comes from (spec sections 3 and 10)."""

    absolute = "absolute"
    noise = "noise"
    tv = "tv"
    ev = "ev"
    tdv = "tdv"  # TD return variance (Sherstan et al. 2018), spec section 10
    rnd = "rnd"  # random network distillation (Burda et al. 2018), spec section 10


#: Signals from the field rather than the thesis (spec section 10).
FIELD_SIGNALS = (Signal.tdv, Signal.rnd)


class Division(Choice):
    """Eq. 12: the factor applied to sigma_hat (spec section 4)."""

    none = "none"
    signed = "signed"
    abs = "abs"
    signed_batch_mean = "signed_batch_mean"


class Placement(Choice):
    """Where the term enters (spec section 5)."""

    advantage = "advantage"
    reward = "reward"
    objective = "objective"


class TraceDecay(Choice):
    """True Variance: eq. 9 ``v_t`` (``none``) or the as-run ``(kappa lambda)``-discounted sum."""

    none = "none"
    kappa_lmbda = "kappa_lmbda"


class EVTargets(Choice):
    """EV network targets (spec section 3): the pooled variance and number of the rewards still
    to come in the episode (``remaining``, revision 2), or the thesis code's ``sigma_hat`` and
    ``n + N_t + N_t1`` (``as_run``, which diverge)."""

    remaining = "remaining"
    as_run = "as_run"


class BonusNorm(Choice):
    """``sigma_hat`` as computed (``none``) or over its running standard deviation
    (``running_std``, merged once per rollout, as RND normalises its intrinsic reward)."""

    none = "none"
    running_std = "running_std"


class NetworkLoss(Choice):
    """EV network regression: squared errors (``mse``: variance, log count) or the thesis
    code's ``0.5 x`` squared error clipped +-0.2 around the rollout's predictions."""

    mse = "mse"
    clipped_half_mse = "clipped_half_mse"


class NetworkLossScale(Choice):
    """EV network loss: as is (``none``) or times c3, over the mean advantage with a division (as-run)."""

    none = "none"
    c3 = "c3"


def check_sign(value, what: str) -> None:
    """The objective placement's sign is -1 (eq. 6) or +1 (the thesis code)."""
    if value not in (-1, 1):
        raise ValueError(f"{what} must be -1 or +1, got {value!r}")


@dataclass
class Variant:
    """One row of the variant table: entropy c2, variance c3 (or RND's c_int), signal, division."""

    name: str
    entropy_coeff: float = 0.0  # c2
    variance_coeff: float = 0.0  # c3 (0: no variance term)
    signal: Signal | None = None
    division: Division = Division.none
    c_int: float = 0.0  # RND: r' = r + c_int * r_int (spec section 10)

    def __post_init__(self):
        for key in ("entropy_coeff", "variance_coeff", "c_int"):
            check_coefficient(getattr(self, key), f"variant.{key}")
        if self.signal is not None:
            self.signal = Signal.parse(self.signal, "variant.signal")
        self.division = Division.parse(self.division, "variant.division")
        if self.signal is None and self.division != Division.none:
            raise ValueError(
                f"variant {self.name!r} divides by the advantage (division {self.division}) "
                "but has no signal to divide"
            )
        if self.signal == Signal.rnd and self.variance_coeff != 0:
            raise ValueError(
                f"variant {self.name!r}: RND's coefficient is variant.c_int (r' = r + c_int "
                f"r_int), not variant.variance_coeff (got {self.variance_coeff})"
            )
        if self.signal != Signal.rnd and self.c_int != 0:
            raise ValueError(
                f"variant {self.name!r}: c_int is RND's coefficient; signal "
                f"{self.signal} takes variant.variance_coeff (c3)"
            )


@dataclass
class Form:
    """How a variant is realised: placement, True Variance trace, EV targets, network loss,
    bonus normalisation."""

    name: str
    placement: Placement = Placement.advantage
    tv_trace_decay: TraceDecay = TraceDecay.none
    division_override: Division | None = None  # as-run replaces signed/abs divisions
    ev_targets: EVTargets = EVTargets.remaining
    network_loss_scale: NetworkLossScale = NetworkLossScale.none
    network_loss: NetworkLoss = NetworkLoss.mse
    truncation_as_termination: bool = False
    # placement=objective: loss_variance = sign * c3 * mean(sigma * factor); -1: eq. 6
    # maximises the term; +1: the thesis code added c3 * term to the loss it minimised.
    objective_sign: float = -1.0
    bonus_norm: BonusNorm = BonusNorm.none

    def __post_init__(self):
        check_sign(self.objective_sign, "form.objective_sign")
        self.objective_sign = float(self.objective_sign)
        self.placement = Placement.parse(self.placement, "form.placement")
        self.tv_trace_decay = TraceDecay.parse(self.tv_trace_decay, "form.tv_trace_decay")
        if self.division_override is not None:
            self.division_override = Division.parse(
                self.division_override, "form.division_override"
            )
        self.ev_targets = EVTargets.parse(self.ev_targets, "form.ev_targets")
        self.bonus_norm = BonusNorm.parse(self.bonus_norm, "form.bonus_norm")
        self.network_loss_scale = NetworkLossScale.parse(
            self.network_loss_scale, "form.network_loss_scale"
        )
        self.network_loss = NetworkLoss.parse(self.network_loss, "form.network_loss")
        if not isinstance(self.truncation_as_termination, bool):
            raise ValueError(
                "form.truncation_as_termination must be true or false, got "
                f"{self.truncation_as_termination!r}"
            )


@dataclass(frozen=True)
class VarianceSpec:
    """What a variant realised in a form computes: everything the loss is built from.

    ``variant`` and ``form`` are the labels a run is filed under (:func:`label`);
    ``variance_coeff`` is the signal's coefficient (c3, or RND's c_int).
    """

    variant: str
    form: str
    signal: Signal | None
    division: Division
    entropy_coeff: float
    variance_coeff: float
    placement: Placement
    tv_trace: bool
    ev_targets: EVTargets
    network_loss_scale: NetworkLossScale
    network_loss: NetworkLoss
    truncation_as_termination: bool
    objective_sign: float
    bonus_norm: BonusNorm

    def to_dict(self) -> dict:
        """Plain values (strings for choices), for ``summary.json`` and ``config.yaml``."""
        return {
            k: (v.value if isinstance(v, Choice) else v)
            for k, v in dataclasses.asdict(self).items()
        }


#: The thesis' c3, every signal's default strength (RND's c_int too).
THESIS_C3 = 0.06
#: The trace decay of EV and the as-run True Variance is ``KAPPA * lmbda`` (every variant).
KAPPA = 0.99
_C3 = THESIS_C3
VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("original"),
        Variant("original_entropy", entropy_coeff=0.01),
        Variant("absolute", variance_coeff=_C3, signal=Signal.absolute),
        Variant("noise", variance_coeff=_C3, signal=Signal.noise),
        Variant("tv", variance_coeff=_C3, signal=Signal.tv),
        Variant("tvad", variance_coeff=_C3, signal=Signal.tv, division=Division.signed),
        Variant("tvad_abs", variance_coeff=_C3, signal=Signal.tv, division=Division.abs),
        Variant("ev", variance_coeff=_C3, signal=Signal.ev),
        Variant("evad", variance_coeff=_C3, signal=Signal.ev, division=Division.signed),
        Variant("evad_abs", variance_coeff=_C3, signal=Signal.ev, division=Division.abs),
        Variant("tdv", variance_coeff=_C3, signal=Signal.tdv),
        Variant("tdvad", variance_coeff=_C3, signal=Signal.tdv, division=Division.signed),
        Variant("rnd", signal=Signal.rnd, c_int=_C3),
    )
}

FORMS: dict[str, Form] = {
    f.name: f
    for f in (
        Form("effective"),
        Form("paper", placement=Placement.objective),
        Form(
            "thesis_as_run",
            placement=Placement.objective,
            tv_trace_decay=TraceDecay.kappa_lmbda,
            division_override=Division.signed_batch_mean,
            ev_targets=EVTargets.as_run,
            network_loss_scale=NetworkLossScale.c3,
            network_loss=NetworkLoss.clipped_half_mse,
            truncation_as_termination=True,
            objective_sign=1.0,
        ),
    )
}


def get_variant(name: str) -> Variant:
    """The variant called ``name``; a clear error lists the valid names."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; choose one of {sorted(VARIANTS)}")
    return VARIANTS[name]


def get_form(name: str) -> Form:
    """The form called ``name`` (``effective``, ``paper``, ``thesis_as_run``)."""
    if name not in FORMS:
        raise ValueError(f"unknown form {name!r}; choose one of {sorted(FORMS)}")
    return FORMS[name]


def check_placement(placement, division) -> None:
    """Reward placement adds ``c3 * sigma_hat`` before GAE: there is no advantage to divide by."""
    if Placement(placement) == Placement.reward and Division(division) != Division.none:
        raise ValueError(
            f"placement 'reward' adds c3 * sigma_hat to the reward before GAE: it cannot "
            f"divide by the advantage (division {division!r}); use a variant without "
            "division or another placement"
        )


def label(row, table: dict) -> str:
    """``row.name`` if ``row`` is that table entry; else the name with what differs,
    e.g. ``tv[variance_coeff=0.3]``, so that a changed row is never filed under its old name."""
    reference = table.get(row.name)
    if reference is None:
        return row.name
    changed = [
        f"{f.name}={_plain(getattr(row, f.name))}"
        for f in dataclasses.fields(row)
        if f.name != "name" and getattr(row, f.name) != getattr(reference, f.name)
    ]
    return f"{row.name}[{','.join(changed)}]" if changed else row.name


def _plain(value):
    return value.value if isinstance(value, Choice) else value


def realise(variant: Variant, form: Form) -> VarianceSpec:
    """What ``variant`` computes in ``form``, checked.

    * as-run turns every division into the minibatch-mean scalar;
    * RND's intrinsic reward enters the reward before GAE (spec section 10): where the form
      places the term in the advantage (``effective``), RND's goes into the reward; in the
      objective (``paper``) it is inert, like every signal there;
    * the field baselines (``tdv``, ``rnd``) refuse the thesis code's EV network choices
      (clipped, c3-scaled network loss): the thesis never ran them, so there is no as-run
      form to reproduce; RND refuses ``bonus_norm`` (RNDTransform already divides by the
      running std), and ``bonus_norm`` needs a signal;
    * reward placement cannot divide by the advantage.
    """
    division = variant.division
    if form.division_override is not None and division != Division.none:
        division = form.division_override
    placement = form.placement
    coeff = variant.variance_coeff
    if variant.signal in FIELD_SIGNALS and (
        form.network_loss != NetworkLoss.mse or form.network_loss_scale != NetworkLossScale.none
    ):
        raise ValueError(
            f"variant {variant.name!r} ({variant.signal}) is a baseline from the field, which the "
            f"thesis never ran: form {form.name!r} (network_loss {form.network_loss}, "
            f"network_loss_scale {form.network_loss_scale}) reproduces the thesis code's EV "
            "network; use form=effective or form=paper"
        )
    if variant.signal == Signal.rnd:
        coeff = variant.c_int
        if placement == Placement.advantage:
            placement = Placement.reward  # r' = r + c_int r_int (spec section 10)
        if form.bonus_norm != BonusNorm.none:
            raise ValueError(
                "variant 'rnd': RNDTransform already divides the intrinsic reward by its running "
                f"std; form.bonus_norm must be none (got {form.bonus_norm})"
            )
    if variant.signal is None and form.bonus_norm != BonusNorm.none:
        raise ValueError(
            f"form.bonus_norm={form.bonus_norm} normalises a signal, and variant "
            f"{variant.name!r} has none"
        )
    if variant.signal is not None:
        check_placement(placement, division)
    return VarianceSpec(
        variant=label(variant, VARIANTS),
        form=label(form, FORMS),
        signal=variant.signal,
        division=division,
        entropy_coeff=float(variant.entropy_coeff),
        variance_coeff=float(coeff),
        placement=placement,
        tv_trace=form.tv_trace_decay == TraceDecay.kappa_lmbda,
        ev_targets=form.ev_targets,
        network_loss_scale=form.network_loss_scale,
        network_loss=form.network_loss,
        truncation_as_termination=form.truncation_as_termination,
        objective_sign=form.objective_sign,
        bonus_norm=form.bonus_norm,
    )
