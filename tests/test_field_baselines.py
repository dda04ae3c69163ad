"""The field's baselines (spec section 10): RND through TorchRL's own pieces, TD variance in the
loss, bonus normalisation, and which forms they exist in."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import GymEnv, TransformedEnv
from torchrl.envs.transforms import RNDTransform
from torchrl.envs.transforms.rnd import RunningMeanStd
from torchrl.objectives import RNDLoss, ValueEstimators

from torchrl_varcur.objectives import ClipPPOVarianceLoss, get_form, get_variant, realise
from torchrl_varcur.objectives.variants import Form, Variant
from torchrl_varcur.variance.rnd import make_rnd

from .test_loss import KW, OBS, make_actor_critic, make_rollout, variant_loss


def test_rnd_transform_attached_to_an_env_updates_its_statistics():
    # TorchRL puts transforms attached to an env in eval mode, where RNDTransform never
    # updates its statistics; ours does, and its loss shares the very same statistics.
    transform, loss = make_rnd("observation", 3, seed=0)
    assert isinstance(transform, RNDTransform) and isinstance(loss, RNDLoss)
    env = TransformedEnv(GymEnv("Pendulum-v1"), transform)
    assert not transform.training
    env.set_seed(0)
    td = env.rollout(20)
    assert transform.obs_rms.count.item() == pytest.approx(20, abs=1e-3)
    assert transform.reward_rms.count.item() == pytest.approx(20, abs=1e-3)
    assert loss.obs_rms is transform.obs_rms
    assert loss.predictor_network is transform.predictor_network
    # The intrinsic reward is RNDTransform's: the predictor's squared error on normalised
    # next observations, over the running std at that step (here the last one).
    obs = td["next", "observation"][-1:]
    with torch.no_grad():
        x = transform.obs_rms.normalize(obs).clamp(-5, 5)
        err = (transform.predictor_network(x) - transform.target_network(x)).pow(2).mean(-1)
    expected = err / transform.reward_rms.var.sqrt()
    torch.testing.assert_close(td["next", "intrinsic_reward"][-1:, 0], expected.clamp(-5, 5))
    repr(loss)  # torchrl 0.15's RNDLoss has no in_keys: repr raised


def test_rnd_is_the_intrinsic_reward_added_before_gae_and_rnd_loss_trains_the_predictor():
    actor, critic = make_actor_critic()
    transform, rnd_loss = make_rnd("observation", OBS, seed=0)
    loss = variant_loss("rnd", actor, critic, rnd_loss=rnd_loss, **KW)
    assert loss.placement == "reward" and loss.variance_coeff == 0.06
    td = make_rollout(actor)
    reward = td["next", "reward"].clone()
    loss.value_estimator(td)
    torch.testing.assert_close(td["variance_bonus"], td["next", "intrinsic_reward"])
    torch.testing.assert_close(
        td["next", "reward"], reward + 0.06 * td["next", "intrinsic_reward"], rtol=0, atol=0
    )
    flat = td.reshape(-1)
    mask_state = rnd_loss.get_extra_state()["rng_state"]
    global_state = torch.get_rng_state()
    out = loss(flat)
    # RND's mask comes from its own stream: torch's global one is untouched ...
    assert torch.equal(torch.get_rng_state(), global_state)
    # ... and the loss is TorchRL's RNDLoss (its masked mean) with that stream's draws.
    torch.set_rng_state(mask_state)
    reference = RNDLoss.forward(rnd_loss, flat)["loss_predictor"]
    torch.testing.assert_close(out["loss_variance_net"], reference)
    out["loss_variance_net"].backward()
    assert all(p.grad is not None for p in rnd_loss.predictor_network.parameters())
    assert all(p.grad is None for p in rnd_loss.target_network.parameters())


def test_td_variance_in_the_loss_trains_j_on_its_target():
    actor, critic = make_actor_critic()
    loss = variant_loss("tdvad", actor, critic, **KW)
    # gamma and lambda follow the value estimator: meta-discount (0.99 x 0.95)^2.
    assert loss.signal.meta_discount == (0.99 * 0.95) ** 2
    td = make_rollout(actor)
    loss.value_estimator(td)
    with torch.no_grad():
        v, v1 = critic(td.clone())["state_value"], critic(td["next"].clone())["state_value"]
    live = (~td["next", "terminated"]).float()
    delta = td["next", "reward"] + 0.99 * live * v1 - v
    torch.testing.assert_close(td["td_error"], delta, rtol=1e-5, atol=1e-6)
    net = loss.variance_network
    with torch.no_grad():
        j = net(td.select("observation").copy())["return_variance"]
    torch.testing.assert_close(td["variance_bonus"], j)
    flat = td.reshape(-1)
    out = loss(flat)
    expected = (
        (net(flat.select("observation").copy())["return_variance"] - flat["variance_target"])
        .pow(2)
        .mean()
    )
    torch.testing.assert_close(out["loss_variance_net"], expected)


def test_bonus_norm_divides_by_the_running_std_merged_once_per_rollout():
    actor, critic = make_actor_critic()
    loss = variant_loss("tv", actor, critic, form="effective", bonus_norm="running_std", **KW)
    rms = loss.value_estimator.bonus_rms
    reference = RunningMeanStd(shape=())
    for seed in (1, 2):
        td = make_rollout(actor, seed=seed)
        loss.value_estimator(td)
        raw = td["variance_bonus_raw"]
        reference.update(raw)
        torch.testing.assert_close(td["variance_bonus"], raw / reference.var.sqrt())
        count = rms.count.clone()
        loss.value_estimator(td)  # TorchRL's scripts re-estimate every epoch: no second merge
        assert torch.equal(rms.count, count)
    torch.testing.assert_close(rms.var, reference.var)
    # Checkpointed with the loss.
    assert "_value_estimator.bonus_rms.var" in loss.state_dict()


def test_which_forms_the_field_baselines_exist_in():
    for name in ("tdv", "tdvad", "rnd"):
        for form in ("effective", "paper"):
            realise(get_variant(name), get_form(form))
        with pytest.raises(ValueError, match="never ran"):
            realise(get_variant(name), get_form("thesis_as_run"))
    # Paper form: RND's term goes into the objective, inert like every signal there.
    assert realise(get_variant("rnd"), get_form("paper")).placement == "objective"
    with pytest.raises(ValueError, match="already divides"):
        realise(get_variant("rnd"), Form("effective", bonus_norm="running_std"))
    with pytest.raises(ValueError, match="c_int"):
        Variant("rnd", signal="rnd", variance_coeff=0.1)
    with pytest.raises(ValueError, match="c_int"):
        Variant("tv", signal="tv", variance_coeff=0.1, c_int=0.1)
    with pytest.raises(ValueError, match="c_int"):
        Variant("rnd", signal="rnd", c_int=-1.0)
    with pytest.raises(ValueError, match="bonus_norm"):
        Form("effective", bonus_norm="zscore")
    with pytest.raises(ValueError, match="rnd_loss"):
        ClipPPOVarianceLoss.from_variant("rnd", *make_actor_critic())
    assert (
        realise(Variant("rnd", signal="rnd", c_int=0.5), get_form("effective")).variance_coeff
        == 0.5
    )


def test_without_the_transform_rnd_names_what_is_missing():
    actor, critic = make_actor_critic()
    loss = variant_loss("rnd", actor, critic, **KW)
    td = make_rollout(actor).exclude(("next", "intrinsic_reward"))
    with pytest.raises(KeyError, match="RNDTransform"):
        loss.value_estimator(td)


def test_the_field_variants_keep_torchrl_s_other_estimators():
    actor, critic = make_actor_critic()
    loss = ClipPPOVarianceLoss.from_variant("tdv", actor, critic, **KW)
    loss.make_value_estimator(ValueEstimators.TDLambda, gamma=0.9, lmbda=0.5)
    assert loss.signal.meta_discount == pytest.approx(0.45**2)
    td = make_rollout(actor)
    loss.value_estimator(td)
    assert torch.isfinite(td["variance_target"]).all()
    assert isinstance(td, TensorDict)


def test_td_error_is_the_critic_s_under_reward_placement_and_as_run_time_limits():
    actor, critic = make_actor_critic()
    td = make_rollout(actor)
    truncated = td["next", "done"] & ~td["next", "terminated"]
    assert truncated.any()
    # Reward placement: delta is the TD error of the shaped reward GAE used; time limits
    # taken as terminations (as-run): no bootstrap after them.
    loss = variant_loss(
        "tdv", actor, critic, placement="reward", truncation_as_termination=True, **KW
    )
    loss.value_estimator(td)
    with torch.no_grad():
        v, v1 = critic(td.clone())["state_value"], critic(td["next"].clone())["state_value"]
    live = (~td["next", "done"]).float()  # terminated = done, as the as-run estimator saw it
    shaped = td["next", "reward_extrinsic"] + 0.06 * td["variance_bonus"]
    torch.testing.assert_close(td["next", "reward"], shaped)
    torch.testing.assert_close(td["td_error"], shaped + 0.99 * live * v1 - v, rtol=1e-5, atol=1e-6)
    assert torch.equal(td["next", "terminated"] | truncated, td["next", "done"])  # flags kept


def test_bonus_norm_with_reward_placement_merges_once_though_the_signal_runs_twice():
    actor, critic = make_actor_critic()
    loss = variant_loss("tdv", actor, critic, placement="reward", bonus_norm="running_std", **KW)
    td = make_rollout(actor)
    reward = td["next", "reward"].clone()
    loss.value_estimator(td)
    rms = loss.value_estimator.bonus_rms
    reference = RunningMeanStd(shape=())
    reference.update(td["variance_bonus_raw"])
    assert torch.equal(rms.count, reference.count)
    bonus = td["variance_bonus_raw"] / reference.var.sqrt()
    torch.testing.assert_close(td["variance_bonus"], bonus)
    torch.testing.assert_close(td["next", "reward"], reward + 0.06 * bonus)


def test_new_targets_take_time_on_any_dimension():
    from torchrl_varcur.variance.functional import (
        remaining_count,
        remaining_count_target,
        remaining_variance_target,
        return_variance_target,
        segment_variance,
    )

    g = torch.Generator().manual_seed(0)
    r, j, s, n1 = (torch.rand(3, 17, 1, generator=g) + 1 for _ in range(4))
    done = torch.rand(3, 17, 1, generator=g) < 0.2
    term = done & (torch.rand(3, 17, 1, generator=g) < 0.5)

    def targets(x, time_dim):
        r, j, s, n1, done, term = x
        v, n = (
            segment_variance(r, done, time_dim=time_dim),
            remaining_count(done, time_dim=time_dim),
        )
        return (
            remaining_count_target(n.float(), n1, done, time_dim=time_dim),
            remaining_variance_target(v, n.float(), s, n1, done, time_dim=time_dim),
            return_variance_target(r, j, done, term, 0.8, time_dim=time_dim),
        )

    data = (r, j, s, n1, done, term)
    time_first = [x.transpose(0, 1) for x in data]  # [T, B, 1], time_dim=0
    for a, b in zip(targets(data, -2), targets(time_first, 0), strict=True):
        torch.testing.assert_close(a, b.transpose(0, 1))


def test_rnd_under_the_objective_placement_trains_like_original(tmp_path):
    # RND's mask is drawn from its own stream: under the paper form, where the term is
    # inert, actor and critic end bitwise equal to original's (the predictor trains apart).
    from torchrl_varcur.trainers import VarianceTrainer

    from .test_trainer import make_cfg

    runs = {}
    for variant in ("original", "rnd"):
        trainer = VarianceTrainer(make_cfg(f"variant={variant}", "form=paper"), tmp_path / variant)
        trainer.fit()
        runs[variant] = trainer
    for net in ("actor", "critic"):
        for a, b in zip(
            getattr(runs["original"], net).parameters(),
            getattr(runs["rnd"], net).parameters(),
            strict=True,
        ):
            assert torch.equal(a, b), net
    assert runs["rnd"].metrics.rows[-1]["loss_variance_net"] > 0


def test_rnd_refuses_what_it_cannot_do():
    actor, critic = make_actor_critic()
    with pytest.raises(ValueError, match="reduction='mean'"):
        variant_loss("rnd", actor, critic, reduction="sum", **KW)
    from torchrl_varcur.variance.rnd import RNDBonus

    stock = RNDLoss(torch.nn.Linear(3, 4), torch.nn.Linear(3, 4))
    with pytest.warns(UserWarning, match="raw observations"):
        RNDBonus(stock)
    with pytest.raises(ValueError, match="has none"):
        realise(get_variant("original"), Form("effective", bonus_norm="running_std"))


def _scaled_pair(scale: float):
    """Actor, a critic whose values are ``scale`` x the unscaled one's, and a rollout whose
    rewards are ``scale`` x: every TD error is ``scale`` x the unscaled one's."""
    actor, critic = make_actor_critic()
    with torch.no_grad():
        last = [m for m in critic.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.weight.mul_(scale)
        last.bias.mul_(scale)
    td = make_rollout(actor)
    td["next", "reward"] = td["next", "reward"] * scale
    return actor, critic, td


def _fit_j(loss, td, steps: int) -> list[float]:
    """Adam on J's regression alone, on one rollout's targets; the loss at each step."""
    opt = torch.optim.Adam(loss.variance_network.parameters(), lr=3e-4)
    flat = td.reshape(-1)
    history = []
    for _ in range(steps):
        value = loss(flat)["loss_variance_net"]
        opt.zero_grad()
        value.backward()
        opt.step()
        history.append(value.item())
    return history


def test_td_variance_on_a_reward_of_scale_100():
    # Why J's regression stalls on an unnormalised reward: its targets are in the reward's
    # squared units (sum (gamma lambda)^2l delta^2), here 1e4 x those of scale 1, while J
    # starts at softplus(.) ~ 0.7 and Adam moves it by about its learning rate per step.
    # td_error_norm divides delta by its running root mean square: J's targets, its
    # regression and sigma_hat are then the same at any scale.
    runs = {}
    for scale in (1.0, 100.0):
        for norm in ("none", "running_std"):
            actor, critic, td = _scaled_pair(scale)
            torch.manual_seed(0)
            loss = variant_loss("tdv", actor, critic, td_error_norm=norm, **KW)
            loss.value_estimator(td)
            runs[scale, norm] = (td, loss, _fit_j(loss, td.clone(), steps=150))
    raw_1, raw_100 = runs[1.0, "none"][2], runs[100.0, "none"][2]
    assert raw_100[0] > 1e3 * raw_1[0]  # the squared scale
    assert raw_100[-1] > 0.9 * raw_100[0]  # 150 steps barely dent it
    normed_1, normed_100 = runs[1.0, "running_std"], runs[100.0, "running_std"]
    torch.testing.assert_close(normed_100[0]["variance_target"], normed_1[0]["variance_target"])
    torch.testing.assert_close(normed_100[0]["variance_bonus"], normed_1[0]["variance_bonus"])
    assert normed_100[2] == pytest.approx(normed_1[2], rel=1e-4)  # the same regression
    assert normed_100[2][-1] < 0.7 * normed_100[2][0]  # and it learns (32 -> 20 here)
    raw = normed_100[0]["td_error_raw"]
    assert torch.allclose(raw / raw.pow(2).mean().sqrt(), normed_100[0]["td_error"], rtol=1e-3)
    with pytest.raises(ValueError, match="td_error_norm normalises the TD error"):
        variant_loss("evad", *make_actor_critic(), td_error_norm="running_std", **KW)


def test_td_error_norm_merges_once_per_rollout_and_is_checkpointed():
    actor, critic, td = _scaled_pair(100.0)
    loss = variant_loss("tdv", actor, critic, td_error_norm="running_std", **KW)
    loss.value_estimator(td)
    rms = loss.value_estimator.td_rms
    count, mean = rms.count.clone(), rms.mean.clone()
    loss.value_estimator(td)  # TorchRL's recipe re-estimates every epoch: no second merge
    assert torch.equal(rms.count, count) and torch.equal(rms.mean, mean)
    loss.value_estimator(make_rollout(actor))  # a new rollout merges
    assert rms.count > count
    other = variant_loss("tdv", *make_actor_critic(), td_error_norm="running_std", **KW)
    other.load_state_dict(loss.state_dict())
    assert torch.equal(other.value_estimator.td_rms.mean, rms.mean)
    assert torch.equal(other.value_estimator.td_rms.count, rms.count)
