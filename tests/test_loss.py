"""ClipPPOVarianceLoss: inert in the thesis' form, effective in ours (spec sections 1, 4, 5)."""

import importlib.util
import pathlib

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl._utils import _standardize
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_varcur.objectives import FORMS, VARIANTS, ClipPPOVarianceLoss
from torchrl_varcur.variance import (
    PooledVarianceEstimator,
    TrueVarianceEstimator,
    make_variance_network,
)
from torchrl_varcur.variance.functional import variance_term

OBS, ACT, B, T = 5, 2, 4, 16
ROOT = pathlib.Path(__file__).resolve().parents[1]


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


def make_rollout(actor, critic, seed=1, reward=None, done_p=0.1):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, T + 1, OBS, generator=g)
    done = torch.rand(B, T, 1, generator=g) < done_p
    td = TensorDict(
        {
            "observation": obs[:, :-1],
            "next": {
                "observation": obs[:, 1:],
                "reward": torch.randn(B, T, 1, generator=g) if reward is None else reward,
                "done": done,
                "terminated": done & (torch.rand(B, T, 1, generator=g) < 0.5),
            },
        },
        [B, T],
    )
    with torch.no_grad():
        actor(td)
        GAE(gamma=0.99, lmbda=0.95, value_network=critic)(td)
    return td


def grads(loss_module, td, params):
    for p in params:
        p.grad = None
    out = loss_module(td)
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    total.backward()
    return [p.grad.clone() for p in params], out


KW = {"entropy_bonus": False, "normalize_advantage": True, "critic_coeff": 0.5, "clip_value": 0.2}


@pytest.mark.parametrize("variant", ["absolute", "noise", "tv", "tvad", "tvad_abs", "ev", "evad"])
@pytest.mark.parametrize("form", ["paper", "thesis_as_run"])
def test_objective_placement_is_inert(variant, form):
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic)
    plain = ClipPPOLoss(actor, critic, **KW)
    ours = ClipPPOVarianceLoss.from_variant(variant, actor, critic, form=form, **KW)
    assert ours.placement == "objective"
    with torch.no_grad():
        ours.estimator(td)
    params = list(actor.parameters()) + list(critic.parameters())
    g_plain, out_plain = grads(plain, td.reshape(-1), params)
    g_ours, out_ours = grads(ours, td.reshape(-1), params)
    for a, b in zip(g_plain, g_ours, strict=True):
        assert torch.equal(a, b)
    # The term changes the reported loss only.
    assert out_ours["loss_variance"].item() != 0.0
    assert not out_ours["loss_variance"].requires_grad
    assert torch.equal(out_plain["loss_objective"], out_ours["loss_objective"])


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
    ours = ClipPPOVarianceLoss(actor, critic, variance_coeff=0.06, division=division, **kw)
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
    ours = ClipPPOVarianceLoss(
        actor, critic, variance_coeff=0.5, **{**KW, "normalize_advantage": False}
    )
    ref = ClipPPOLoss(actor, critic, **{**KW, "normalize_advantage": False})
    shifted = td.clone().set("advantage", td["advantage"] + 1.0)
    torch.testing.assert_close(
        ours(td)["loss_objective"], ref(shifted)["loss_objective"], rtol=0, atol=0
    )


def test_reward_placement_shapes_reward_before_gae():
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic).exclude(
        "advantage", "value_target", "state_value", ("next", "state_value")
    )
    TrueVarianceEstimator()(td)
    ours = ClipPPOVarianceLoss(actor, critic, placement="reward", variance_coeff=0.3, **KW)
    ours.make_value_estimator(gamma=0.99, lmbda=0.95)
    shaped = td.clone()
    shaped["next", "reward"] = td["next", "reward"] + 0.3 * td["variance_bonus"]
    ref = ClipPPOLoss(actor, critic, **KW)
    ref.make_value_estimator(gamma=0.99, lmbda=0.95)
    torch.testing.assert_close(ours(td)["loss_objective"], ref(shaped)["loss_objective"])
    assert ("next", "reward_extrinsic") not in td.keys(True)  # the input is left alone
    # With an advantage computed outside, the reward must have been shaped first.
    gae_td = td.clone()
    GAE(gamma=0.99, lmbda=0.95, value_network=critic)(gae_td)
    with pytest.raises(RuntimeError, match="shape_reward"):
        ours(gae_td.reshape(-1))
    pre = td.clone()
    ours.shape_reward(pre)
    torch.testing.assert_close(pre["next", "reward"], shaped["next", "reward"])
    with pytest.raises(RuntimeError, match="already"):
        ours.shape_reward(pre)


def test_diagnostics_and_keys():
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic)
    loss = ClipPPOVarianceLoss.from_variant("evad", actor, critic, **KW)
    loss.estimator(td)
    out = loss(td.reshape(-1))
    plain = ClipPPOLoss(actor, critic, **KW)(td.reshape(-1))
    assert set(plain.keys()) <= set(out.keys())
    for key in (
        "loss_variance",
        "loss_variance_net",
        "variance_bonus_mean",
        "variance_bonus_std",
        "division_clamped_frac",
    ):
        assert key in out.keys(), key
    adv = _standardize(td.reshape(-1)["advantage"])
    torch.testing.assert_close(out["division_clamped_frac"], (adv.abs() < 0.1).float().mean())
    # The EV network trains through loss_variance_net only.
    out["loss_variance_net"].backward()
    assert all(p.grad is not None for p in loss.variance_network.parameters())
    assert all(p.grad is None for p in actor.parameters())


def test_loss_runs_its_estimator_when_bonus_missing():
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic)
    loss = ClipPPOVarianceLoss(actor, critic, estimator=TrueVarianceEstimator(), **KW)
    with_bonus = td.clone()
    TrueVarianceEstimator()(with_bonus)
    torch.testing.assert_close(loss(td)["loss_objective"], loss(with_bonus)["loss_objective"])


@pytest.mark.parametrize("form", sorted(FORMS))
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_and_form_runs(variant, form):
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic)
    kw = {k: v for k, v in KW.items() if k != "entropy_bonus"}
    loss = ClipPPOVarianceLoss.from_variant(variant, actor, critic, form=form, **kw)
    if loss.estimator is not None:
        loss.estimator(td)
    torch.manual_seed(0)  # the entropy of a TanhNormal is a sample estimate
    out = loss(td.reshape(-1))
    for key, value in out.items():
        assert torch.isfinite(value).all(), key
    # The trainer indexes minibatches of only the entries the loss reads: same result.
    torch.manual_seed(0)
    selected = loss(td.reshape(-1).select(*loss.minibatch_keys(), strict=False))
    torch.testing.assert_close(selected, out, rtol=0, atol=0)

    spec = VARIANTS[variant]
    assert loss.variance_coeff == spec.variance_coeff
    assert ("loss_entropy" in out.keys()) == (spec.entropy_coeff > 0)


@pytest.mark.parametrize(
    "reward",
    [torch.zeros(B, T, 1), torch.full((B, T, 1), -3.0), torch.full((B, T, 1), 1e4)],
    ids=["zero", "constant", "large-constant"],
)
@pytest.mark.parametrize("variant", ["absolute", "tvad", "evad", "evad_abs"])
def test_numerically_safe_rewards(variant, reward):
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic, reward=reward)
    loss = ClipPPOVarianceLoss.from_variant(variant, actor, critic, **KW)
    loss.estimator(td)
    flat = td.reshape(-1)
    flat["advantage"] = torch.zeros_like(flat["advantage"])  # zero advantages too
    out = loss(flat)
    for key, value in out.items():
        assert torch.isfinite(value).all(), key


def test_untrained_network_with_counts_near_one_is_finite():
    net = make_variance_network(["observation"], in_features=OBS)
    with torch.no_grad():
        last = net.module.mlp[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([-30.0, -30.0]))  # var ~ 0, count ~ 1 + 1e-13
    actor, critic = make_actor_critic()
    td = make_rollout(actor, critic, done_p=0.5)
    PooledVarianceEstimator(net)(td)
    for key in ("variance_bonus", "variance_target", "count_target"):
        assert torch.isfinite(td[key]).all()
    loss = ClipPPOVarianceLoss(actor, critic, division="signed", variance_network=net, **KW)
    assert all(torch.isfinite(v).all() for v in loss(td.reshape(-1)).values())


def test_bad_arguments_raise():
    actor, critic = make_actor_critic()
    with pytest.raises(ValueError, match="variance_coeff"):
        ClipPPOVarianceLoss(actor, critic, variance_coeff=-0.1)
    with pytest.raises(ValueError, match="variance_coeff"):
        ClipPPOVarianceLoss(actor, critic, variance_coeff=float("nan"))
    with pytest.raises(ValueError, match="placement"):
        ClipPPOVarianceLoss(actor, critic, placement="value")
    with pytest.raises(ValueError, match="division"):
        ClipPPOVarianceLoss(actor, critic, division="log")
    with pytest.raises(ValueError, match="eps"):
        ClipPPOVarianceLoss(actor, critic, eps=0.0)
    with pytest.raises(ValueError, match="no advantage"):
        ClipPPOVarianceLoss(actor, critic, placement="reward", division="signed")
    with pytest.raises(ValueError, match="unknown variant"):
        ClipPPOVarianceLoss.from_variant("curious", actor, critic)
    with pytest.raises(ValueError, match="unknown form"):
        ClipPPOVarianceLoss.from_variant("tv", actor, critic, form="literal")


def _custom_pipeline():
    spec = importlib.util.spec_from_file_location(
        "custom_pipeline", ROOT / "examples" / "custom_pipeline.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("variant", ["absolute", "noise", "tv", "tvad", "ev"])
def test_short_training_in_thesis_form_ends_bitwise_equal_to_original(variant):
    pipeline = _custom_pipeline()
    quiet = {"iterations": 2, "frames_per_batch": 200, "epochs": 2, "log": lambda *_: None}
    reference, _ = pipeline.run("original", **quiet)
    actor, _ = pipeline.run(variant, form="thesis_as_run", **quiet)
    for a, b in zip(reference.parameters(), actor.parameters(), strict=True):
        assert torch.equal(a, b)
    # ... and the effective form does move the policy elsewhere.
    moved, _ = pipeline.run(variant, form="effective", **quiet)
    assert any(
        not torch.equal(a, b)
        for a, b in zip(reference.parameters(), moved.parameters(), strict=True)
    )


def test_custom_pipeline_example_trains_evad():
    rewards = _custom_pipeline().run(
        "evad", iterations=3, frames_per_batch=200, epochs=2, log=lambda *_: None
    )[1]
    assert len(rewards) == 3 and all(torch.isfinite(torch.tensor(rewards)))
