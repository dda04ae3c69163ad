"""The thesis' variants (spec section 6) and the three forms they come in (spec section 1).

``VARIANTS`` is the table of section 6; ``FORMS`` says how each form realises it:

* ``effective`` (default): the term reaches the policy gradient through the advantage;
* ``paper``: the equations as printed (eq. 6: the term added to the objective);
* ``thesis_as_run``: what the thesis code computed (objective placement, minibatch-mean
  division, discounted True Variance, the growing count target, the network loss scaled by
  c3, TimeLimit truncation treated as termination).

``conf/variant/*.yaml`` mirror these tables for Hydra; a test keeps the two in step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

SIGNALS = ("absolute", "noise", "tv", "ev")
KAPPA = 0.99


@dataclass(frozen=True)
class Variant:
    """One row of the variant table: entropy c2, variance c3, signal and division."""

    name: str
    entropy_coeff: float = 0.0
    variance_coeff: float = 0.0
    signal: str | None = None
    division: str = "none"


@dataclass(frozen=True)
class Form:
    """How a variant is realised: placement, True Variance trace, count target, network loss."""

    placement: str = "advantage"
    tv_trace_decay: str = "none"  # "none": eq. 9 (v_t); "kappa_lmbda": as-run discounted sum
    division_override: str | None = None  # as-run replaces signed/abs divisions
    count_target: str = "remaining"
    network_loss_scale: str = "none"  # "none" | "c3" (as-run; divided by mean(A) with a division)
    truncation_as_termination: bool = False


_C3 = 0.06
VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("original"),
        Variant("original_entropy", entropy_coeff=0.01),
        Variant("absolute", variance_coeff=_C3, signal="absolute"),
        Variant("noise", variance_coeff=_C3, signal="noise"),
        Variant("tv", variance_coeff=_C3, signal="tv"),
        Variant("tvad", variance_coeff=_C3, signal="tv", division="signed"),
        Variant("tvad_abs", variance_coeff=_C3, signal="tv", division="abs"),
        Variant("ev", variance_coeff=_C3, signal="ev"),
        Variant("evad", variance_coeff=_C3, signal="ev", division="signed"),
        Variant("evad_abs", variance_coeff=_C3, signal="ev", division="abs"),
    )
}

FORMS: dict[str, Form] = {
    "effective": Form(),
    "paper": Form(placement="objective"),
    "thesis_as_run": Form(
        placement="objective",
        tv_trace_decay="kappa_lmbda",
        division_override="signed_batch_mean",
        count_target="as_run",
        network_loss_scale="c3",
        truncation_as_termination=True,
    ),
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


def realise(variant: Variant, form: Form) -> Variant:
    """The variant with the form's division applied (as-run turns every division into
    the minibatch-mean scalar)."""
    if form.division_override is not None and variant.division != "none":
        return replace(variant, division=form.division_override)
    return variant
