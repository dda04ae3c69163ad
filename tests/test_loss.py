"""ClipPPOVarianceLoss: inert in the thesis' form, effective in ours (spec sections 1, 4, 5)."""

import functools
import importlib.util
import inspect
import pathlib
import sys

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl._utils import _standardize
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss, ValueEstimators
from torchrl.objectives.value import GAE

from torchrl_varcur.objectives import (
    FORMS,
    VARIANTS,
    ClipPPOVarianceLoss,
    WithVarianceSignal,
    get_form,
    get_variant,
    realise,
)
from torchrl_varcur.variance import (
    PooledVarianceEstimator,
    TrueVarianceEstimator,
    make_variance_network,
)
from torchrl_varcur.variance.functional import variance_term
from torchrl_varcur.variance.rnd import make_rnd

OBS, ACT, B, T = 5, 2, 4, 16
ROOT = pathlib.Path(__file__).resolve().parents[1]
SIGNAL_VARIANTS = sorted(v for v, row in VARIANTS.items() if row.signal is not None)


# The only pairs that do not exist: the field baselines have no as-run form.
REFUSED = {(v, "thesis_as_run") for v in ("tdv", "tdvad", "rnd")}


def pairs(variants, forms):
    return [(v, f) for v in variants for f in forms if (v, f) not in REFUSED]


def test_exactly_the_listed_pairs_are_refused():
    for v in VARIANTS:
        for f in FORMS:
            if (v, f) in REFUSED:
                with pytest.raises(ValueError, match="never ran"):
                    realise(get_variant(v), get_form(f))
            else:
                realise(get_variant(v), get_form(f))


def make_actor_critic(seed=0):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(MLP(OBS, 2 * ACT, num_cells=[16]), NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        return_log_prob=True,
    )
    critic = ValueOperator(MLP(OBS, 1, num_cells=[16]), in_keys=["observation"])
    return actor, critic


def make_rollout(actor, critic=None, seed=1, reward=None, done_p=0.1):
    """A ``[B, T]`` rollout with actions and log-probs; with ``critic``, GAE's advantage."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, T + 1, OBS, generator=g)
    done = torch.rand(B, T, 1, generator=g) < done_p
    td = TensorDict(
        {
            "observation": obs[:, :-1],
            "next": {
                "observation": obs[:, 1:],
                "reward": torch.randn(B, T, 1, generator=g) if reward is None else reward,
                # What RND's transform writes during collection (read by the rnd variant).
                "intrinsic_reward": torch.rand(B, T, 1, generator=g),
                "done": done,
                "terminated": done & (torch.rand(B, T, 1, generator=g) < 0.5),
            },
        },
        [B, T],
        names=[None, "time"],
    )
    with torch.no_grad():
        actor(td)
        if critic is not None:
            GAE(gamma=0.99, lmbda=0.95, value_network=critic)(td)
    return td


def grads(loss_module, td, params):
    for p in params:
        p.grad = None
    out = loss_module(td)
    total = sum(v.sum() for k, v in out.items() if k.startswith("loss_"))
    total.backward()
    return [p.grad.clone() for p in params], out


KW = {"entropy_bonus": False, "normalize_advantage": True, "critic_coeff": 0.5, "clip_value": 0.2}


def variant_loss(variant, actor, critic, form="effective", **kw):
    if VARIANTS[variant].signal == "rnd":
        kw.setdefault("rnd_loss", make_rnd("observation", OBS, seed=0)[1])
    loss = ClipPPOVarianceLoss.from_variant(variant, actor, critic, form=form, **kw)
    return loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)


@pytest.mark.parametrize(("variant", "form"), pairs(SIGNAL_VARIANTS, ["paper", "thesis_as_run"]))
def test_objective_placement_is_inert(variant, form):
    actor, critic = make_actor_critic()
    td = make_rollout(actor)
    ours = variant_loss(variant, actor, critic, form=form, **KW)
    assert ours.placement == "objective"
    plain = ClipPPOLoss(actor, critic, **KW)
    plain.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    if ours.truncation_as_termination:  # the as-run value estimator's first step
        td["next", "terminated"] = td["next", "done"].clone()
    plain_td = td.clone()
    plain.value_estimator(plain_td)
    ours.value_estimator(td)
    torch.testing.assert_close(td["advantage"], plain_td["advantage"], rtol=0, atol=0)
    params = list(actor.parameters()) + list(critic.parameters())
    g_plain, out_plain = grads(plain, plain_td.reshape(-1), params)
    g_ours, out_ours = grads(ours, td.reshape(-1), params)
    for a, b in zip(g_plain, g_ours, strict=True):
        assert torch.equal(a, b)
    # The term changes the reported loss only.
    assert out_ours["loss_variance"].item() != 0.0
    assert not out_ours["loss_variance"].requires_grad
    assert torch.equal(out_plain["loss_objective"], out_ours["loss_objective"])
    # Sign: eq. 6 maximises + c3 sigma (paper: -c3 mean); the thesis code added + c3 mean.
    expected_sign = 1.0 if form == "thesis_as_run" else -1.0
    assert torch.sign(out_ours["loss_variance"]) == expected_sign * torch.sign(
        out_ours["variance_term_mean"]
    )


def _hand_advantage(td, loss, normalize):
    adv = td["advantage"]
    if normalize:
        adv = _standardize(adv)
    term, _ = variance_term(td["variance_bonus"], adv, loss.division, loss.eps)
    return adv + loss.variance_coeff * term


@pytest.mark.parametrize("division", ["none", "signed", "abs", "signed_batch_mean"])
@pytest.mark.parametrize("normalize", [False, True])
def test_advantage_placement_equals_clip_ppo_with_shifted_advantage(division, normalize):
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic)
    TrueVarianceEstimator()(td)
    kw = {**KW, "normalize_advantage": normalize}
    ours = ClipPPOVarianceLoss(
        actor,
        critic,
        signal=TrueVarianceEstimator(),
        variance_coeff=0.06,
        division=division,
        **kw,
    )
    flat = td.reshape(-1)
    shifted = flat.clone().set("advantage", _hand_advantage(flat, ours, normalize))
    plain = ClipPPOLoss(actor, critic, **{**kw, "normalize_advantage": False})
    out, ref = ours(flat), plain(shifted)
    torch.testing.assert_close(out["loss_objective"], ref["loss_objective"], rtol=0, atol=0)
    torch.testing.assert_close(out["loss_critic"], ref["loss_critic"], rtol=0, atol=0)
    assert out["loss_variance"].item() == 0.0
    params = list(actor.parameters())
    g_ours, _ = grads(ours, flat, params)
    g_orig, _ = grads(ClipPPOLoss(actor, critic, **kw), flat, params)
    assert any(not torch.allclose(a, b) for a, b in zip(g_ours, g_orig, strict=True))


def test_advantage_placement_with_constant_bonus_only_shifts():
    # A constant bonus with division none shifts every advantage equally.
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic).reshape(-1)
    td["variance_bonus"] = torch.full_like(td["advantage"], 2.0)
    kw = {**KW, "normalize_advantage": False}
    ours = ClipPPOVarianceLoss(
        actor, critic, signal=TrueVarianceEstimator(), variance_coeff=0.5, **kw
    )
    ref = ClipPPOLoss(actor, critic, **kw)
    shifted = td.clone().set("advantage", td["advantage"] + 1.0)
    torch.testing.assert_close(
        ours(td)["loss_objective"], ref(shifted)["loss_objective"], rtol=0, atol=0
    )


def test_reward_placement_shapes_reward_before_gae():
    actor, critic = make_actor_critic()
    td = make_rollout(actor)
    ours = ClipPPOVarianceLoss(
        actor,
        critic,
        signal=TrueVarianceEstimator(),
        placement="reward",
        variance_coeff=0.3,
        **KW,
    )
    ours.make_value_estimator(gamma=0.99, lmbda=0.95)
    shaped = td.clone()
    shaped["next", "reward"] = (
        td["next", "reward"] + 0.3 * TrueVarianceEstimator()(td.clone())["variance_bonus"]
    )
    ref = ClipPPOLoss(actor, critic, **KW)
    ref.make_value_estimator(gamma=0.99, lmbda=0.95)
    # The loss computing its own advantage (ClipPPOLoss's path) shapes first ...
    torch.testing.assert_close(ours(td)["loss_objective"], ref(shaped)["loss_objective"])
    assert ("next", "reward_extrinsic") not in td.keys(True)  # the input is left alone
    # ... and so does its value estimator, once per rollout or again each epoch.
    once = td.clone()
    ours.value_estimator(once)
    twice = once.clone()
    ours.value_estimator(twice)
    for rollout in (once, twice):
        torch.testing.assert_close(rollout["next", "reward"], shaped["next", "reward"])
        torch.testing.assert_close(rollout["next", "reward_extrinsic"], td["next", "reward"])
    torch.testing.assert_close(once["advantage"], twice["advantage"], rtol=0, atol=0)
    # With an advantage computed outside, unshaped: refused.
    gae_td = td.clone()
    GAE(gamma=0.99, lmbda=0.95, value_network=critic)(gae_td)
    TrueVarianceEstimator()(gae_td)
    with pytest.raises(KeyError, match="not shaped"):
        ours(gae_td.reshape(-1))


def test_diagnostics_and_keys():
    actor, critic = make_actor_critic()
    td = make_rollout(actor)
    loss = variant_loss("evad", actor, critic, **KW)
    loss.value_estimator(td)
    out = loss(td.reshape(-1))
    plain = ClipPPOLoss(actor, critic, **KW)(td.reshape(-1))
    assert set(plain.keys()) <= set(out.keys())
    assert set(out.keys()) == set(loss.out_keys) | {"explained_variance"} - {"entropy"}
    for key in (
        "loss_variance",
        "loss_variance_net",
        "variance_bonus_mean",
        "variance_bonus_std",
        "variance_term_mean",
        "division_clamped_frac",
    ):
        assert key in out.keys(), key
        assert key in loss.out_keys, key
    adv = _standardize(td.reshape(-1)["advantage"])
    torch.testing.assert_close(out["division_clamped_frac"], (adv.abs() < 0.1).float().mean())
    # The EV network trains through loss_variance_net only.
    out["loss_variance_net"].backward()
    assert all(p.grad is not None for p in loss.variance_network.parameters())
    assert all(p.grad is None for p in actor.parameters())


def test_a_forgotten_estimator_call_is_an_error_not_a_minibatch_estimate():
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic)  # GAE ran, the variance step did not
    loss = variant_loss("tv", actor, critic, **KW)
    with pytest.raises(KeyError, match="loss.value_estimator"):
        loss(td.reshape(-1))
    # ... and the signal itself refuses a flat minibatch: it would treat samples as time.
    with pytest.raises(ValueError, match="no dimension named 'time'"):
        TrueVarianceEstimator()(td.reshape(-1))


@pytest.mark.parametrize(("variant", "form"), pairs(sorted(VARIANTS), sorted(FORMS)))
def test_every_variant_and_form_runs(variant, form):
    actor, critic = make_actor_critic()
    td = make_rollout(actor)
    kw = {k: v for k, v in KW.items() if k != "entropy_bonus"}
    loss = variant_loss(variant, actor, critic, form=form, **kw)
    loss.value_estimator(td)
    state = {k: v.clone() for k, v in loss.state_dict().items() if torch.is_tensor(v)}
    extra = {k: v for k, v in loss.state_dict().items() if not torch.is_tensor(v)}
    torch.manual_seed(0)  # the entropy of a TanhNormal is a sample estimate
    out = loss(td.reshape(-1))
    for key, value in out.items():
        assert torch.isfinite(value).all(), key
    # The trainer indexes minibatches of only the loss's in_keys: same result (from the same
    # state: RND's mask stream is the loss's own).
    loss.load_state_dict({**state, **extra})
    torch.manual_seed(0)
    selected = loss(td.reshape(-1).select(*loss.in_keys, strict=False))
    torch.testing.assert_close(selected, out, rtol=0, atol=0)

    spec = VARIANTS[variant]
    assert loss.variance_coeff == realise(spec, get_form(form)).variance_coeff
    repr(loss)
    assert loss.entropy_coeff.item() == pytest.approx(spec.entropy_coeff)
    assert "loss_entropy" in out.keys()  # ClipPPOLoss's default entropy_bonus=True is kept


@pytest.mark.parametrize(
    "reward",
    [torch.zeros(B, T, 1), torch.full((B, T, 1), -3.0), torch.full((B, T, 1), 1e4)],
    ids=["zero", "constant", "large-constant"],
)
@pytest.mark.parametrize("variant", ["absolute", "tvad", "evad", "evad_abs"])
def test_numerically_safe_rewards(variant, reward):
    actor, critic = make_actor_critic()
    td = make_rollout(actor, reward=reward)
    loss = variant_loss(variant, actor, critic, **KW)
    loss.value_estimator(td)
    flat = td.reshape(-1)
    flat["advantage"] = torch.zeros_like(flat["advantage"])  # zero advantages too
    out = loss(flat)
    for key, value in out.items():
        assert torch.isfinite(value).all(), key


def test_untrained_network_with_counts_near_one_is_finite():
    net = make_variance_network(["observation"], OBS)
    with torch.no_grad():
        last = net.module.mlp[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([-30.0, -30.0]))  # var ~ 0, count ~ 1 + 1e-13
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic, done_p=0.5)
    PooledVarianceEstimator(net)(td)
    for key in ("variance_bonus", "variance_target", "count_target"):
        assert torch.isfinite(td[key]).all()
    loss = ClipPPOVarianceLoss(
        actor, critic, signal=PooledVarianceEstimator(net), division="signed", **KW
    )
    assert all(torch.isfinite(v).all() for v in loss(td.reshape(-1)).values())


def test_bad_arguments_raise():
    actor, critic = make_actor_critic()
    with pytest.raises(ValueError, match="variance_coeff"):
        ClipPPOVarianceLoss(actor, critic, variance_coeff=-0.1)
    with pytest.raises(ValueError, match="variance_coeff"):
        ClipPPOVarianceLoss(actor, critic, variance_coeff=float("nan"))
    with pytest.raises(ValueError, match="unknown placement"):
        ClipPPOVarianceLoss(actor, critic, placement="value")
    with pytest.raises(ValueError, match="unknown division"):
        ClipPPOVarianceLoss(actor, critic, division="log")
    with pytest.raises(ValueError, match="eps"):
        ClipPPOVarianceLoss(actor, critic, eps=0.0)
    with pytest.raises(ValueError, match="objective_sign"):
        ClipPPOVarianceLoss(actor, critic, objective_sign=0.5)
    with pytest.raises(ValueError, match="cannot divide"):
        ClipPPOVarianceLoss(actor, critic, placement="reward", division="signed")
    with pytest.raises(ValueError, match="unknown variant"):
        ClipPPOVarianceLoss.from_variant("curious", actor, critic)
    with pytest.raises(ValueError, match="unknown form"):
        ClipPPOVarianceLoss.from_variant("tv", actor, critic, form="literal")
    lazy = ValueOperator(MLP(out_features=1, num_cells=[4]), in_keys=["observation"])
    with pytest.raises(ValueError, match="in_features"):
        ClipPPOVarianceLoss.from_variant("ev", actor, lazy)


def test_bonus_and_advantage_shapes_must_match():
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic).reshape(-1)
    td["variance_bonus"] = torch.ones(td.shape[0])  # [N] against the advantage's [N, 1]
    loss = ClipPPOVarianceLoss(actor, critic, signal=TrueVarianceEstimator(), **KW)
    with pytest.raises(ValueError, match="must match"):
        loss(td)
    for division in ("none", "signed", "abs", "signed_batch_mean"):  # the public function too
        with pytest.raises(ValueError, match="must match"):
            variance_term(td["variance_bonus"], td["advantage"], division)


def test_a_bare_loss_uses_the_bonus_its_batch_carries():
    # No estimator: a variance_bonus computed elsewhere is read from the batch, as TorchRL's
    # losses read their inputs; the reference is ClipPPOLoss on A + c3 * sigma_hat.
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic).reshape(-1)
    bonus = torch.rand(td["advantage"].shape, generator=torch.Generator().manual_seed(4))
    kw = {**KW, "normalize_advantage": False}
    loss = ClipPPOVarianceLoss(actor, critic, variance_coeff=0.3, placement="advantage", **kw)
    shifted = td.clone()
    shifted["advantage"] = td["advantage"] + 0.3 * bonus
    params = list(actor.parameters()) + list(critic.parameters())
    g_ref, out_ref = grads(ClipPPOLoss(actor, critic, **kw), shifted, params)
    td["variance_bonus"] = bonus
    g_ours, out_ours = grads(loss, td, params)
    assert torch.equal(out_ours["loss_objective"], out_ref["loss_objective"])
    for a, b in zip(g_ref, g_ours, strict=True):
        assert torch.equal(a, b)
    assert out_ours["variance_bonus_mean"] == pytest.approx(bonus.mean().item())
    assert "variance_bonus" in loss.in_keys  # td.select(*loss.in_keys) keeps it
    _, out_selected = grads(loss, td.select(*loss.in_keys, strict=False), params)
    assert torch.equal(out_selected["loss_objective"], out_ours["loss_objective"])
    # Without a bonus in the batch, it is ClipPPOLoss.
    del td["variance_bonus"]
    _, out_plain = grads(loss, td, params)
    _, out_clip = grads(ClipPPOLoss(actor, critic, **kw), td, params)
    assert torch.equal(out_plain["loss_objective"], out_clip["loss_objective"])


@pytest.mark.parametrize("variant", ["absolute", "noise", "tv"])
def test_a_forgotten_value_estimator_is_an_error_on_a_flat_minibatch(variant):
    actor, critic = make_actor_critic()
    td = make_rollout(actor)  # no advantage: the loss would compute it
    loss = variant_loss(variant, actor, critic, **KW)
    with pytest.raises(ValueError, match="no advantage and no 'time' dimension"):
        loss(td.reshape(-1)[torch.randperm(B * T)])
    loss(td)  # on the rollout itself ([B, T], time named), the loss estimates as ClipPPOLoss


@pytest.mark.parametrize("make", ["coeff_zero", "original"])
def test_without_a_signal_terminated_is_gae_s_business(make):
    # TorchRL's GAE reads done where terminated is missing; ClipPPOLoss accepts such a batch.
    actor, critic = make_actor_critic()
    td = make_rollout(actor)
    del td["next", "terminated"]
    if make == "original":
        ours = ClipPPOVarianceLoss.from_variant("original", actor, critic, **KW)
    else:
        ours = ClipPPOVarianceLoss(actor, critic, variance_coeff=0.0, **KW)
    ours.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    plain = ClipPPOLoss(actor, critic, **KW)
    plain.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    a, b = td.clone(), td.clone()
    ours.value_estimator(a)
    plain.value_estimator(b)
    assert torch.equal(a["advantage"], b["advantage"])
    assert torch.equal(
        ours(a.reshape(-1))["loss_objective"], plain(b.reshape(-1))["loss_objective"]
    )
    # A signal tells a time limit from a termination: it needs the flag.
    tv = variant_loss("tv", actor, critic, **KW)
    with pytest.raises(KeyError, match="which the variance signal needs"):
        tv.value_estimator(td.clone())


# ---- ClipPPOLoss's whole contract: swapping the class name loses nothing --------------------
def _pair(**kw):
    actor, critic = make_actor_critic()
    return actor, critic, ClipPPOLoss(actor, critic, **kw), ClipPPOVarianceLoss(actor, critic, **kw)


@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
@pytest.mark.parametrize("functional", [True, False])
@pytest.mark.parametrize("normalize", [True, False])
@pytest.mark.parametrize("precomputed", [True, False])
def test_without_a_signal_it_is_clip_ppo_loss(reduction, functional, normalize, precomputed):
    kw = {"reduction": reduction, "functional": functional, "normalize_advantage": normalize}
    actor, critic, plain, ours = _pair(**kw)
    td = make_rollout(actor, critic if precomputed else None)
    data = td.reshape(-1) if precomputed else td
    params = list(actor.parameters()) + list(critic.parameters())
    torch.manual_seed(0)
    g_plain, out_plain = grads(plain, data.clone(), params)
    torch.manual_seed(0)
    g_ours, out_ours = grads(ours, data.clone(), params)
    for a, b in zip(g_plain, g_ours, strict=True):
        assert torch.equal(a, b)
    for key in out_plain.keys():
        assert torch.equal(out_plain[key], out_ours[key]), key
    # loss_variance is there, zero, and shaped like the other loss_* terms.
    assert out_ours["loss_variance"].shape == out_ours["loss_objective"].shape
    assert not out_ours["loss_variance"].any()


def test_advantage_norm_is_updated_as_clip_ppo_loss_updates_it():
    from torchrl.modules.value_norm import RunningValueNorm

    actor, critic = make_actor_critic()
    plain = ClipPPOLoss(actor, critic, advantage_norm=RunningValueNorm(shape=(1,)))
    ours = ClipPPOVarianceLoss(
        actor,
        critic,
        advantage_norm=RunningValueNorm(shape=(1,)),
        signal=TrueVarianceEstimator(),
    )
    td = make_rollout(actor)  # no advantage: both losses compute it and update the norm
    for _ in range(2):
        torch.manual_seed(0)
        a = plain(td.clone())
        torch.manual_seed(0)
        b = ours(td.clone())
    torch.testing.assert_close(
        plain.advantage_norm.state_dict(), ours.advantage_norm.state_dict(), rtol=0, atol=0
    )
    assert not torch.equal(a["loss_objective"], b["loss_objective"])  # the term acts


def test_defaults_and_deprecated_aliases_are_clip_ppo_loss_s():
    actor, critic = make_actor_critic()
    plain, ours = ClipPPOLoss(actor, critic), ClipPPOVarianceLoss(actor, critic)
    for attr in ("entropy_bonus", "normalize_advantage", "loss_critic_type", "reduction"):
        assert getattr(plain, attr) == getattr(ours, attr), attr
    for buf in ("entropy_coeff", "critic_coeff", "clip_epsilon"):
        assert torch.equal(getattr(plain, buf), getattr(ours, buf)), buf
    aliased = ClipPPOVarianceLoss(actor=actor, critic=critic)
    assert aliased.actor_network is not None and aliased.critic_network is not None
    aliased = ClipPPOVarianceLoss.from_variant("tv", actor=actor, critic=critic)
    assert aliased.critic_network is not None
    # from_variant: the caller's ClipPPOLoss arguments win over the variant's c2.
    loss = ClipPPOVarianceLoss.from_variant("original", actor, critic, entropy_coeff=0.02)
    assert loss.entropy_coeff.item() == pytest.approx(0.02)
    loss = ClipPPOVarianceLoss.from_variant("original", actor, critic, entropy_coeff=0.0)
    td = make_rollout(actor, critic).reshape(-1)
    assert loss(td)["loss_entropy"].item() == 0.0


def test_keyword_call_and_select_out_keys():
    # ClipPPOLoss's @dispatch: tensors as keyword arguments named after the in_keys
    # ("next_reward" for ("next", "reward")), a tuple of the selected out_keys back.
    actor, critic, plain, ours = _pair()
    td = make_rollout(actor, critic).reshape(-1)

    def kwargs_for(loss):
        return {
            "_".join(key) if isinstance(key, tuple) else key: td[key]
            for key in loss.in_keys
            if key in td.keys(True)
        }

    for loss in (plain, ours):
        loss.select_out_keys("loss_objective", "loss_critic")
        out = loss(**kwargs_for(loss))
        assert isinstance(out, tuple) and len(out) == 2
        # The same entries as a tensordict (ClipPPOLoss's in_keys lack the advantage, so
        # it estimates one from the given entries either way).
        full = loss(td.select(*(k for k in loss.in_keys if k in td.keys(True))))
        torch.testing.assert_close(out[0], full["loss_objective"], rtol=0, atol=0)
        torch.testing.assert_close(out[1], full["loss_critic"], rtol=0, atol=0)
    # With the advantage given, both losses return the same numbers.
    a, b = plain(td.clone()), ours(td.clone())
    assert torch.equal(a["loss_objective"], b["loss_objective"])


def test_set_keys_reach_the_value_estimator_and_the_signal():
    actor, critic = make_actor_critic()
    loss = variant_loss("tv", actor, critic, **KW)
    loss.set_keys(advantage="adv", variance_bonus="sigma")
    td = make_rollout(actor)
    loss.value_estimator(td)
    assert "adv" in td.keys() and "sigma" in td.keys() and "advantage" not in td.keys()
    assert "sigma" in loss.in_keys and "adv" in loss.in_keys
    out = loss(td.reshape(-1))
    assert torch.isfinite(out["variance_bonus_mean"])


@pytest.mark.parametrize("value_type", [ValueEstimators.TD0, ValueEstimators.TDLambda])
def test_other_torchrl_value_estimators_get_the_variance_step(value_type):
    actor, critic = make_actor_critic()
    loss = ClipPPOVarianceLoss.from_variant("tv", actor, critic, **KW)
    loss.make_value_estimator(value_type, gamma=0.99)
    assert isinstance(loss.value_estimator, WithVarianceSignal)
    td = make_rollout(actor)
    loss.value_estimator(td)
    assert "variance_bonus" in td.keys() and "advantage" in td.keys()
    # The default estimator, built lazily as TorchRL does, is wrapped too.
    lazy = ClipPPOVarianceLoss.from_variant("tv", actor, critic, **KW)
    assert isinstance(lazy.value_estimator, WithVarianceSignal)


def test_the_hook_we_override_is_still_clip_ppo_loss_s():
    # The one private extension point we use: if TorchRL renames or re-signs it, fail here.
    params = list(inspect.signature(ClipPPOLoss._maybe_normalize_advantage).parameters)
    assert params == ["self", "advantage", "tensordict", "update_norm"]


def test_realised_spec_records_what_the_form_changes():
    spec = realise(get_variant("evad"), get_form("thesis_as_run"))
    assert spec.division == "signed_batch_mean" and spec.placement == "objective"
    assert spec.variant == "evad" and spec.form == "thesis_as_run"
    changed = realise(
        type(get_variant("tv"))("tv", variance_coeff=0.3, signal="tv"), get_form("effective")
    )
    assert changed.variant == "tv[variance_coeff=0.3]"


def _custom_pipeline():
    spec = importlib.util.spec_from_file_location(
        "custom_pipeline", ROOT / "examples" / "custom_pipeline.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_QUIET = {"iterations": 2, "frames_per_batch": 200, "epochs": 2, "log": lambda *_: None}


@functools.cache
def _original_as_run() -> tuple[torch.Tensor, ...]:
    # The reference of every variant below, trained once per test process. The pipeline seeds
    # torch and its env itself; the rest of the process' state it runs under (torch's thread
    # count) is the same for every test of this file, which none of them changes.
    actor, _ = _custom_pipeline().run("original", form="thesis_as_run", **_QUIET)
    return tuple(p.detach().clone() for p in actor.parameters())


@pytest.mark.parametrize(
    "variant", ["absolute", "noise", "tv", "tvad", "tvad_abs", "ev", "evad", "evad_abs"]
)
def test_short_training_in_thesis_form_ends_bitwise_equal_to_original(variant):
    # (The field baselines have no as-run form; their inertness under the objective
    # placement is test_objective_placement_is_inert's paper case.)
    pipeline = _custom_pipeline()
    # As-run treats time limits as terminal: compare with original under the same rule.
    reference = _original_as_run()
    actor, _ = pipeline.run(variant, form="thesis_as_run", **_QUIET)
    for a, b in zip(reference, actor.parameters(), strict=True):
        assert torch.equal(a, b)
    # ... and the effective form does move the policy elsewhere.
    moved, _ = pipeline.run(variant, form="effective", **_QUIET)
    assert any(not torch.equal(a, b) for a, b in zip(reference, moved.parameters(), strict=True))


@pytest.mark.parametrize("variant", ["evad", "tdv", "rnd"])
def test_custom_pipeline_example_trains(variant):
    rewards = _custom_pipeline().run(
        variant, iterations=3, frames_per_batch=200, epochs=2, log=lambda *_: None
    )[1]
    assert len(rewards) == 3 and all(torch.isfinite(torch.tensor(rewards)))


@pytest.mark.parametrize("variant", ["evad", "tv", "original"])
def test_torchrl_ppo_mujoco_recipe_steps_every_network(variant, tmp_path):
    pytest.importorskip("gymnasium.envs.mujoco")
    spec = importlib.util.spec_from_file_location("ppo_mujoco", ROOT / "examples" / "ppo_mujoco.py")
    example = importlib.util.module_from_spec(spec)
    sys.modules["ppo_mujoco"] = example  # its Config is a dataclass
    spec.loader.exec_module(example)
    cfg = example.Config(
        variant=variant,
        total_frames=400,
        frames_per_batch=200,
        mini_batch_size=50,
        ppo_epochs=2,
        test_interval=400,
        num_test_episodes=1,
        logger_backend="csv",
        log_dir=str(tmp_path),
    )
    loss, optim = example.train(cfg, log=lambda *_: None)
    stepped = {id(p) for group in optim.param_groups for p in group["params"] if optim.state.get(p)}
    networks = {"actor": loss.actor_network, "critic": loss.critic_network}
    if variant == "evad":
        networks["variance"] = loss.variance_network
    for name, net in networks.items():
        params = list(net.parameters())
        assert params and all(id(p) in stepped for p in params), name
        assert all(optim.state[p]["step"] == 2 * 2 * 4 for p in params), name


def _marked(line: str):
    """A line's ``pack:`` marker in examples/ppo_mujoco.py: ``(code, "new" | "was <line>")``."""
    code, sep, marker = line.partition("  # pack: ")
    return (code, marker.replace("  # fmt: skip", "").strip()) if sep else (line, None)


def test_the_recipe_port_differs_from_the_recipe_only_in_its_pack_lines():
    # Undo every marked line: what is left is TorchRL's recipe with ClipPPOLoss and GAE.
    source = (ROOT / "examples" / "ppo_mujoco.py").read_text().splitlines()
    plain, marked = [], 0
    for line in source:
        code, marker = _marked(line)
        if marker is None:
            plain.append(line)
            continue
        marked += 1
        indent = code[: len(code) - len(code.lstrip())]
        if marker != "new":
            assert marker.startswith("was "), line
            plain.append(indent + marker[len("was ") :])
    text = "\n".join(plain)
    compile(text, "ppo_mujoco_plain.py", "exec")  # a script, not a fragment
    assert "torchrl_varcur" not in text and "variance" not in text.split('"""', 2)[2]
    assert "ClipPPOLoss(" in text and "GAE(gamma=cfg.gamma" in text
    assert 'loss["loss_critic"] + loss["loss_objective"] + loss["loss_entropy"]' in text
    assert marked <= 12  # the variance term is a handful of lines in TorchRL's recipe


def test_the_readme_snippet_is_the_example_s_code():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## The variance components in your own TorchRL pipeline")[1]
    snippet = section.split("```python")[1].split("```")[0]
    example = [
        line.replace("  # fmt: skip", "").strip()
        for line in (ROOT / "examples" / "ppo_mujoco.py").read_text().splitlines()
    ]
    lines = [
        line.strip()
        for line in snippet.splitlines()
        if line.strip() and not line.strip().startswith("#")
    ]
    # In the example's order: each line found after the previous one.
    position = 0
    for line in lines:
        assert line in example[position:], (
            f"{line!r} is not in ppo_mujoco.py (after line {position})"
        )
        position = example.index(line, position) + 1


def test_the_old_names_still_work_for_one_release(tmp_path):
    # Issue 19's renames: variance_estimator= -> signal=, VarianceBonusBase -> VarianceSignal,
    # VarianceValueEstimator -> WithVarianceSignal; a checkpoint of the old key names loads.
    actor, critic = make_actor_critic()
    with pytest.warns(DeprecationWarning, match="is now signal"):
        old = ClipPPOVarianceLoss(actor, critic, variance_estimator=TrueVarianceEstimator())
    assert isinstance(old.signal, TrueVarianceEstimator)
    with pytest.warns(DeprecationWarning, match="now loss.signal"):
        assert old.variance_estimator is old.signal
    with pytest.warns(DeprecationWarning, match="VarianceBonusBase is now VarianceSignal"):
        from torchrl_varcur.variance import VarianceBonusBase
    from torchrl_varcur.variance import VarianceSignal

    assert VarianceBonusBase is VarianceSignal
    net = make_variance_network(["observation"], OBS, seed=0)
    loss = ClipPPOVarianceLoss(actor, critic, signal=PooledVarianceEstimator(net))
    state = loss.state_dict()
    renamed = {k.replace("signal.", "variance_estimator.", 1): v for k, v in state.items()}
    assert any(k.startswith("variance_estimator.") for k in renamed)
    fresh = ClipPPOVarianceLoss(
        *make_actor_critic(),
        signal=PooledVarianceEstimator(make_variance_network(["observation"], OBS, seed=1)),
    )
    fresh.load_state_dict(renamed)
    for key, value in fresh.state_dict().items():
        assert torch.equal(value, state[key]), key
