"""Packs of seeds (spec section 12) against their single runs, and against themselves.

References: the single run of each seed (its env, initial weights, value estimator, loss,
clipping and Adam step, its random stream), the committed record of a run made before
packing existed, each seed's own TorchRL loss run alone (for the batched and the vmapped
loss), an uninterrupted pack (for kill and resume), and packs whose other seeds differ or
whose rollout was perturbed.

Tolerances: a packed seed's update runs as batched matrix products (or TorchRL's loss under
``torch.vmap``), whose kernels may sum in another order than the single run's; where the
test asserts closeness rather than equality, it is 1e-5 relative on losses and estimates and
1e-6 absolute on parameters after two Adam steps (Adam divides by the gradient's running
RMS, so a rounding difference in a near-zero gradient moves a weight by at most about
lr x 1e-3).
"""

import dataclasses
import json
import math
import re
import shutil
import sys

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type

from tests.test_trainer import (
    ROOT,
    SMALL,
    comparable,
    kill_when_written,
    make_cfg,
    same_numbers,
    same_summary,
)
from torchrl_varcur.analysis.collect import collect_runs
from torchrl_varcur.envs.batched import PandaBatchEnv
from torchrl_varcur.envs.transforms import RunningMoments
from torchrl_varcur.modules.stacked import (
    ROW_UNIT,
    ParameterStack,
    StackedParameters,
    seed_batched_copy,
    stack_parameters,
    vmap_over_seeds,
)
from torchrl_varcur.objectives import VARIANTS
from torchrl_varcur.objectives.packed import PackedVarianceLoss, packed_loss_unsupported
from torchrl_varcur.records.files import CheckpointError, load_checkpoint
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.records.run_dir import DERIVED_KEYS, read_record_config
from torchrl_varcur.trainers import ConfigError, PackedPPOTrainer, PPOTrainer, VarianceTrainer
from torchrl_varcur.trainers.components import env_options
from torchrl_varcur.trainers.engines import SeedPack, seed_run_dir
from torchrl_varcur.trainers.env_factory import make_transformed_env
from torchrl_varcur.trainers.provenance import cpu_model

from . import scripts

RESULTS = ROOT / "docs" / "results" / "panda_reach_fast" / "study_reach"


# ---- the env and its normalisers -----------------------------------------------------------
@pytest.mark.parametrize("name", ["PandaReachDecoyDense", "PandaPushDense"])
def test_pack_env_rows_are_the_single_envs_bitwise(name):
    pack = PandaBatchEnv(name, num_envs=3, pack=[3, 7])
    singles = [PandaBatchEnv(name, num_envs=3, seed=s) for s in (3, 7)]
    assert pack.batch_size == (2, 3) and pack.action_spec.shape == (2, 3, 3)
    actions = torch.rand(2 * 50 + 5, 2, 3, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1
    td_pack = pack.reset()
    td_single = [env.reset() for env in singles]
    for t in range(len(actions)):  # across an episode end: the second episode's draws too
        for k in range(2):
            for key in td_single[k].keys(True, True):
                assert torch.equal(td_pack[k][key], td_single[k][key]), (t, k, key)
        if td_pack.get("done").all():
            td_pack = pack.reset()
            td_single = [env.reset() for env in singles]
            continue
        td_pack.set("action", actions[t])
        td_pack = pack.step(td_pack).get("next")
        for k, env in enumerate(singles):
            td_single[k].set("action", actions[t, k])
            td_single[k] = env.step(td_single[k]).get("next")
    states = pack.get_random_state()
    for k, env in enumerate(singles):
        for a, b in zip(states[3 * k : 3 * k + 3], env.get_random_state(), strict=True):
            assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    with pytest.raises(ValueError, match="seed=None"):
        PandaBatchEnv(name, num_envs=3, seed=0, pack=[1])


@pytest.mark.parametrize("shape", [(), (4,)])
def test_grouped_moments_are_one_set_of_moments_per_group(shape):
    rng = np.random.default_rng(0)
    grouped = RunningMoments(shape, groups=3)
    alone = [RunningMoments(shape) for _ in range(3)]
    for n in (1, 5, 0, 40):
        loc = np.array([1.0, -3.0, 50.0]).reshape(3, *(1,) * (2 + len(shape)))
        batch = loc + 2.0 * rng.normal(size=(3, n, 2, *shape))
        grouped.update(torch.as_tensor(batch))
        for k in range(3):
            alone[k].update(batch[k])
    for k in range(3):
        assert grouped.count[k] == alone[k].count
        np.testing.assert_allclose(grouped.mean[k].numpy(), alone[k].mean.numpy(), rtol=1e-13)
        np.testing.assert_allclose(grouped.m2[k].numpy(), alone[k].m2.numpy(), rtol=1e-12)
        np.testing.assert_allclose(grouped.std(1e-8)[k], alone[k].std(1e-8), rtol=1e-13)
    fresh = RunningMoments(shape, groups=2)
    assert torch.equal(fresh.std(1e-8), torch.ones(2, *shape, dtype=torch.float64))
    with pytest.raises(ValueError, match="lead with them"):
        grouped.update(np.zeros((2, *shape)))


# ---- stacked modules ----------------------------------------------------------------------
#: Parameter shapes for the stacked leaves: whole rows of ROW_UNIT floats and odd sizes
#: (a Beta head's 6 biases, a critic's 1, a 0-d scalar), which fill part of a padded row.
LEAF_SHAPES = [(64, 13), (64,), (6, 64), (6,), (1,), (), (7, 5)]


class _Params(torch.nn.Module):
    def __init__(self, seed, shapes=LEAF_SHAPES):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        for i, shape in enumerate(shapes):
            self.register_parameter(f"p{i}", torch.nn.Parameter(torch.randn(shape, generator=g)))


def _grads(step, seed, shapes=LEAF_SHAPES):
    # Seed `seed`'s gradients at `step`, spanning magnitudes 1e-4 .. 10.
    g = torch.Generator().manual_seed(1000 * seed + step)
    return [torch.randn(s, generator=g) * 10.0 ** (step % 6 - 4) for s in shapes]


def _stacked_pack(seeds, shapes=LEAF_SHAPES):
    modules = [_Params(s, shapes) for s in seeds]
    names = [n for n, _ in modules[0].named_parameters()]
    return modules, StackedParameters(modules, names)


def test_stacked_parameters_are_each_modules_own_tensors_as_rows():
    originals = [{n: p.detach().clone() for n, p in _Params(s).named_parameters()} for s in (4, 5)]
    modules, stacked = _stacked_pack((4, 5))
    # The values kept; each parameter a view of its row (a write to the leaf shows in it).
    for module, original in zip(modules, originals, strict=True):
        for name, p in module.named_parameters():
            assert torch.equal(p, original[name]) and isinstance(p, torch.nn.Parameter), name
    for i, leaf in enumerate(stacked.leaves):
        assert leaf.is_leaf and leaf.requires_grad and leaf.shape[1] % ROW_UNIT == 0
        name = stacked.names[i]
        assert torch.equal(stacked.view(i, leaf), torch.stack([o[name] for o in originals]))
        with torch.no_grad():
            leaf[1] += 1.0
        p = dict(modules[1].named_parameters())[stacked.names[i]]
        assert torch.equal(p, originals[1][stacked.names[i]] + 1.0)
        assert torch.equal(
            dict(modules[0].named_parameters())[stacked.names[i]], originals[0][stacked.names[i]]
        )
    # A gradient of the views reaches the leaves, row k the gradient of module k's own terms.
    params = stacked()
    weights = torch.tensor([2.0, -3.0])
    total = sum((params.get(n).reshape(2, -1) ** 2).sum(1) @ weights for n in stacked.names)
    total.backward()
    for i, (name, leaf) in enumerate(zip(stacked.names, stacked.leaves, strict=True)):
        for k in range(2):
            p = dict(modules[k].named_parameters())[name]
            assert torch.equal(stacked.row(i, leaf.grad, k), 2 * weights[k] * p.detach()), name
        assert not leaf.grad[:, stacked.shapes[i].numel() :].any()  # the padding: none
    # A parameter left out of training would be trained as a row: refused.
    fixed = _Params(6)
    fixed.p0.requires_grad_(False)
    with pytest.raises(ValueError, match="require no grad"):
        StackedParameters([fixed, _Params(7)], [n for n, _ in fixed.named_parameters()])


def test_adam_on_the_leaves_is_each_seeds_own_adam_wherever_the_seed_sits():
    # Against each module's own fused Adam (the single run's), and bitwise against the same
    # seed in another place of another pack (one process against a part of a split pack).
    # Fused Adam's scalar tail rounds differently from its vector lanes in a few elements per
    # thousand steps; many 7-float tensors give it a chance to show: with unpadded rows
    # (ROW_UNIT = 1) five of them differ here, as the split-pack test fails.
    shapes = [*LEAF_SHAPES, *[(7,)] * 40]
    five, stacked5 = _stacked_pack((0, 1, 2, 3, 4), shapes)
    two, stacked2 = _stacked_pack((3, 4), shapes)
    alone = [_Params(s, shapes) for s in (3, 4)]
    optims = [
        torch.optim.Adam(s.leaves, lr=1e-3, eps=1e-5, fused=True) for s in (stacked5, stacked2)
    ]
    own = [torch.optim.Adam(m.parameters(), lr=1e-3, eps=1e-5, fused=True) for m in alone]
    for step in range(150):
        grads = {s: _grads(step, s, shapes) for s in range(5)}
        for stacked, seeds in ((stacked5, (0, 1, 2, 3, 4)), (stacked2, (3, 4))):
            for i, leaf in enumerate(stacked.leaves):
                leaf.grad = torch.zeros_like(leaf)
                for k, s in enumerate(seeds):
                    stacked.row(i, leaf.grad, k).copy_(grads[s][i])
        for module, s in zip(alone, (3, 4), strict=True):
            for p, g in zip(module.parameters(), grads[s], strict=True):
                p.grad = g
        for optim in (*optims, *own):
            optim.step()
    for j, s in enumerate((3, 4)):
        ours = dict(five[s].named_parameters())
        for name, p in two[j].named_parameters():
            assert torch.equal(ours[name], p), (s, name)  # its place in the pack: no matter
        for name, p in alone[j].named_parameters():
            torch.testing.assert_close(ours[name], p, rtol=1e-6, atol=1e-7)


def test_per_seed_clipping_is_clip_grad_norm_of_each_seeds_groups():
    # Against torch's clip_grad_norm_ of each module's groups, and bitwise against the same
    # seeds at other places of another pack.
    groups = [[0, 1, 2], [3, 4], [5, 6]]
    scale = {0: 1e-3, 1: 1.0, 2: 30.0, 3: 7.0, 4: 1e-2}  # under, near and over the bound
    packs = {seeds: _stacked_pack(seeds)[1] for seeds in ((0, 1, 2, 3, 4), (3, 1))}
    for seeds, stacked in packs.items():
        for i, leaf in enumerate(stacked.leaves):
            leaf.grad = torch.zeros_like(leaf)
            for k, s in enumerate(seeds):
                stacked.row(i, leaf.grad, k).copy_(_grads(0, s)[i] * scale[s])
        stacked.clip_grad_norm_(groups, 0.5)
    five, two = packs.values()
    for s in range(5):
        params = list(_Params(s).parameters())
        for p, g in zip(params, _grads(0, s), strict=True):
            p.grad = g * scale[s]
        for group in groups:
            torch.nn.utils.clip_grad_norm_([params[i] for i in group], 0.5)
        for i, p in enumerate(params):
            torch.testing.assert_close(five.row(i, five.leaves[i].grad, s), p.grad)
            if s in (3, 1):
                k = (3, 1).index(s)
                assert torch.equal(
                    five.row(i, five.leaves[i].grad, s), two.row(i, two.leaves[i].grad, k)
                )


#: Losses for the batched update against each seed's own: the variance network and a
#: signed division (evad), the entropy bonus (original_entropy), the angorapy preset, the
#: objective placement with the batch-mean division and the c3-scaled network loss
#: (thesis_as_run), the reward placement, a signal without a network (tvad_abs), the
#: TanhNormal policy without value clipping, and no critic term (c1 = 0).
LOSS_CASES = [
    ("variant=evad",),
    ("variant=original_entropy",),
    ("variant=tvad_abs", "ppo=angorapy", "num_envs=2", "ppo.frames_per_cycle=1024"),
    ("variant=evad", "form=thesis_as_run"),
    ("variant=ev", "form.placement=reward"),
    ("variant=tdvad", "ppo.policy=tanh_normal", "ppo.clip_value=null"),
    ("variant=tv", "ppo.critic_coeff=0"),
]
#: The diagnostics that must differ between the two seeds' references (else a reduction
#: pooled over the seeds would pass unseen).
PER_SEED = ("clip_fraction", "kl_approx", "ESS", "max_ratio", "mean_ratio", "explained_variance")


def _seed_losses_and_references(tmp_path, *overrides):
    """Two seeds' losses, a minibatch of each one's own rollout, and each loss's terms and
    gradients on its own minibatch (TorchRL's loss, reduction="mean")."""
    trainers = [
        VarianceTrainer(make_cfg(*overrides, f"seed={s}"), tmp_path / str(s)) for s in (1, 2)
    ]
    batches = []
    gen = torch.Generator().manual_seed(0)
    for i, t in enumerate(trainers):
        with torch.no_grad():
            rollout = t.env.rollout(64, t.actor, break_when_any_done=False)
            t.estimate(rollout)
        batch = rollout.reshape(-1)[:64].select(*t.loss.in_keys, strict=False)
        # The behaviour policy's log-probabilities and values moved sample by sample, each
        # seed by its own amount: clip fractions (of the ratio and of the value), KL, ESS and
        # ratios then differ between the seeds (at the rollout's own policy they would not).
        keys = t.loss.tensor_keys
        for key, scale in ((keys.sample_log_prob, 0.2), (keys.value, 0.3)):
            if key not in batch.keys():  # the value, without value clipping
                continue
            noise = torch.randn(batch.get(key).shape, generator=gen)
            batch.set(key, batch.get(key) + scale * (i + 1) * noise)
        batches.append(batch)
    reference = []
    for t, batch in zip(trainers, batches, strict=True):
        out = t.loss(batch)
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        grads = {
            n: None if p.grad is None else p.grad.clone() for n, p in t.loss.named_parameters()
        }
        reference.append((out.detach(), grads))
    losses = [t.loss for t in trainers]
    for loss in losses:
        loss.zero_grad(set_to_none=True)
    return losses, torch.stack(batches), reference


def _assert_each_seed_is_its_own_loss(terms, losses, reference):
    total = sum(terms.get(k) for k in terms.keys() if k.startswith("loss_"))
    total.sum().backward()  # into each module's own tensors
    for k, (out, grads) in enumerate(reference):
        assert list(terms.keys()) == list(out.keys())  # the same terms, in the same order
        for key in out.keys():
            torch.testing.assert_close(
                terms.get(key)[k].reshape(()), out.get(key).reshape(()), rtol=1e-5, atol=1e-7
            )
        for name, p in losses[k].named_parameters():
            if grads[name] is None:  # a network no term reaches (the critic, with c1 = 0)
                assert p.grad is None, name
            else:
                torch.testing.assert_close(p.grad, grads[name], rtol=1e-5, atol=1e-7)


def test_vmapped_loss_gives_each_seed_the_gradient_of_its_own_loss(tmp_path):
    losses, batch, reference = _seed_losses_and_references(tmp_path, "variant=evad")
    names = [n for n, _ in losses[0].named_parameters()]
    params = stack_parameters(losses, names)
    losses[0].reduction = "none"

    def one_seed(batch):
        out = losses[0](batch)
        return out.named_apply(lambda n, v: v.mean() if n.startswith("loss_") else v)

    terms = vmap_over_seeds(losses[0], one_seed)(params, batch)
    _assert_each_seed_is_its_own_loss(terms, losses, reference)


@pytest.mark.parametrize("overrides", LOSS_CASES, ids=lambda o: ",".join(o))
def test_batched_loss_gives_each_seed_the_terms_and_gradient_of_its_own_loss(overrides, tmp_path):
    # Each seed's minibatch is its own rollout's: a reduction that pooled the seeds (a
    # mean, a clip fraction, the ESS's logsumexp, the explained variance, the batch-mean
    # division) would give both seeds one number and fail.
    losses, batch, reference = _seed_losses_and_references(tmp_path, *overrides)
    (first, _), (second, _) = reference
    for key in (*PER_SEED, "value_clip_fraction"):
        if key in first.keys():
            assert first.get(key) != second.get(key), key
    packed = PackedVarianceLoss(losses)
    terms = packed(ParameterStack(losses, packed.names)(), batch)
    assert terms.batch_size == torch.Size([2])
    _assert_each_seed_is_its_own_loss(terms, losses, reference)


def test_batched_loss_refuses_what_it_does_not_mirror(tmp_path):
    losses, batch, _ = _seed_losses_and_references(tmp_path, "variant=original")
    assert packed_loss_unsupported(losses[0]) is None
    for attribute, value, reason in (
        ("normalize_advantage", True, "normalize_advantage"),
        ("reduction", "sum", "reduction='sum'"),
    ):
        saved = getattr(losses[0], attribute)
        setattr(losses[0], attribute, value)
        assert reason in packed_loss_unsupported(losses[0])
        with pytest.raises(ValueError, match=re.escape(reason)):
            PackedVarianceLoss(losses)
        setattr(losses[0], attribute, saved)
    # An entropy bonus without a closed form would be sampled from one stream for all seeds.
    losses, batch, _ = _seed_losses_and_references(
        tmp_path / "tanh", "variant=original_entropy", "ppo.policy=tanh_normal"
    )
    packed = PackedVarianceLoss(losses)
    state = torch.get_rng_state()
    with pytest.raises(ValueError, match="analytic entropy"):
        packed(ParameterStack(losses, packed.names)(), batch)
    assert torch.equal(torch.get_rng_state(), state)  # refused before any draw


@pytest.mark.parametrize("policy", ["beta", "tanh_normal"])
def test_pack_policy_is_each_seeds_actor_drawing_from_its_own_stream(policy, tmp_path):
    pack = VarianceTrainer(make_cfg("seed=4", "seeds=3", f"ppo.policy={policy}"), tmp_path)
    td = pack.env.reset()
    states = [m.stream.state for m in pack.members]
    keys = ("action", "action_log_prob")
    with torch.no_grad():
        out = pack.policy(td.clone())  # sampled: each row from its seed's stream
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            mean = pack.policy(td.clone())
        for member, state in zip(pack.members, states, strict=True):
            k = member.index
            torch.set_rng_state(state)  # the stream as its single run holds it
            alone = member.actor(td[k].clone())
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                alone_mean = member.actor(td[k].clone())
            for key in keys:
                torch.testing.assert_close(out.get(key)[k], alone.get(key), rtol=1e-5, atol=1e-5)
                torch.testing.assert_close(
                    mean.get(key)[k], alone_mean.get(key), rtol=1e-6, atol=1e-6
                )
            assert torch.equal(member.stream.state, torch.get_rng_state())  # drew as many
    with pytest.raises(ValueError, match="nn.Linear parameters only"):
        seed_batched_copy(torch.nn.LayerNorm(3), TensorDict({}, [3]))


# ---- a packed seed against its single run ---------------------------------------------------


def _pack_and_singles(tmp_path, *overrides, seeds=(3, 4)):
    singles = [
        VarianceTrainer(make_cfg(*overrides, f"seed={s}"), tmp_path / f"single{s}") for s in seeds
    ]
    pack = VarianceTrainer(
        make_cfg(*overrides, f"seed={seeds[0]}", f"seeds={len(seeds)}"), tmp_path / "pack"
    )
    return pack, singles


def test_pack_members_start_as_their_single_runs(tmp_path):
    pack, singles = _pack_and_singles(
        tmp_path, "variant=ev", "ppo=angorapy", "num_envs=2", "ppo.frames_per_cycle=1024"
    )
    for member, single in zip(pack.members, singles, strict=True):
        own = dict(single.loss.named_parameters())
        for name, p in member.loss.named_parameters():
            assert torch.equal(p, own[name]), name
        for key, buf in single.loss.state_dict().items():
            assert torch.equal(member.loss.state_dict()[key], buf), key
    train, evaluation = pack.env.reset(), pack.eval_env.reset()
    for k, single in enumerate(singles):
        for ours, theirs in (
            (train[k], single.env.reset()),
            (evaluation[k], single.eval_env.reset()),
        ):
            for key in ("observation", "desired_goal", "policy_input_raw"):
                assert torch.equal(ours.get(key), theirs.get(key)), key


CASES = [(v, "effective", ()) for v in sorted(VARIANTS) if v != "rnd"] + [
    ("ev", "effective", ("form.placement=reward",)),
    ("evad", "effective", ("form.bonus_norm=running_std", "ppo.max_grad_norm=0.5")),
    ("tvad", "effective", ("ppo=angorapy", "num_envs=2", "ppo.frames_per_cycle=1024")),
    ("evad", "paper", ()),
    ("tdvad", "paper", ()),
    ("evad", "thesis_as_run", ()),
    ("tvad", "thesis_as_run", ()),
    ("noise", "thesis_as_run", ()),
]


@pytest.mark.parametrize(("variant", "form", "extra"), CASES)
def test_pack_update_equals_each_single_run_given_the_same_rollout(variant, form, extra, tmp_path):
    _check_pack_update_equals_singles(tmp_path, "batched", variant, form, extra)


VMAP_CASES = [
    ("original_entropy", "effective", ()),
    ("tvad", "effective", ("ppo=angorapy", "num_envs=2", "ppo.frames_per_cycle=1024")),
    ("evad", "thesis_as_run", ()),
]


@pytest.mark.parametrize(("variant", "form", "extra"), VMAP_CASES)
def test_vmapped_pack_update_equals_each_single_run(variant, form, extra, tmp_path, monkeypatch):
    # The vmapped update (for losses the batched one does not cover) stays exact too.
    monkeypatch.setattr(SeedPack, "batched_update", False)
    _check_pack_update_equals_singles(tmp_path, "vmap", variant, form, extra)


def _check_pack_update_equals_singles(tmp_path, path, variant, form, extra):
    overrides = [f"variant={variant}", f"form={form}", "ppo.epochs=2", *extra]
    pack, singles = _pack_and_singles(tmp_path, *overrides)
    assert pack.engine.update_path == path
    rollouts = []
    for i, single in enumerate(singles):
        torch.manual_seed(i)
        with torch.no_grad():
            rollouts.append(single.env.rollout(64, single.actor, break_when_any_done=False))
    estimated = pack.estimate(torch.stack([r.clone() for r in rollouts]))
    torch.manual_seed(0)  # the same shuffles: each seed's stream in the state of its run's
    state = torch.get_rng_state()
    for member in pack.members:
        member.stream.state = state.clone()
    pack_losses = pack.optimise(estimated)
    for k, (single, rollout) in enumerate(zip(singles, rollouts, strict=True)):
        single.estimate(rollout)
        for key in ("advantage", "value_target", "variance_bonus"):
            if key in rollout.keys():
                torch.testing.assert_close(
                    estimated[k].get(key), rollout.get(key), rtol=1e-5, atol=1e-6
                )
        torch.set_rng_state(state)
        (losses,) = single.optimise(rollout)  # one seed: one row of means
        assert pack_losses[k].keys() == losses.keys()
        for key, value in losses.items():
            assert math.isclose(pack_losses[k][key], value, rel_tol=1e-5, abs_tol=1e-6), key
        own = dict(single.loss.named_parameters())
        for name, p in pack.members[k].loss.named_parameters():
            torch.testing.assert_close(p, own[name], rtol=0, atol=1e-6)


def test_a_packed_seed_does_not_depend_on_its_pack_and_follows_its_single_run(tmp_path):
    # Seed 3 beside seed 4 (first of its pack) and beside seed 2 (second of its pack): the
    # same numbers bitwise, collection included (its own stream, row-independent kernels).
    overrides = ["variant=evad", "cycles=3"]
    packs = [
        VarianceTrainer(make_cfg(*overrides, f"seed={first}", "seeds=2"), tmp_path / str(first))
        for first in (3, 2)
    ]
    for pack in packs:
        pack.fit()
    ours, other = packs[0].members[0], packs[1].members[1]
    assert ours.cfg.seed == other.cfg.seed == 3
    for a, b in zip(comparable(ours.metrics.rows), comparable(other.metrics.rows), strict=True):
        same_numbers(a, b)
    for (name, p), q in zip(ours.loss.named_parameters(), other.loss.parameters(), strict=True):
        assert torch.equal(p, q), name
    # Its single run: the same stream, so the same episodes and draws; the batched kernels
    # round differently (about 1e-7 relative per step), which three cycles keep below 1e-4.
    single = VarianceTrainer(make_cfg(*overrides, "seed=3"), tmp_path / "single")
    single.fit()
    for a, b in zip(comparable(ours.metrics.rows), comparable(single.metrics.rows), strict=True):
        assert a.keys() == b.keys()
        for key in a:
            assert math.isclose(a[key], b[key], rel_tol=1e-4, abs_tol=1e-5) or (
                math.isnan(a[key]) and math.isnan(b[key])
            ), (key, a[key], b[key])


def test_perturbing_one_seeds_rollout_leaves_the_other_seeds_update_bitwise(tmp_path):
    cfg = make_cfg("variant=evad", "seed=5", "seeds=3", "ppo.epochs=2")
    packs = [VarianceTrainer(cfg, tmp_path / f"p{i}") for i in range(2)]
    torch.manual_seed(0)
    with torch.no_grad():
        rollout = packs[0].env.rollout(64, packs[0].policy, break_when_any_done=False)
    perturbed = rollout.clone()
    perturbed["next", "reward"][2] += 1.0
    perturbed["policy_input"][2] *= -1.0
    results = []
    for pack, data in zip(packs, (rollout, perturbed), strict=True):
        torch.manual_seed(1)
        results.append(pack.optimise(pack.estimate(data.clone())))
    for k in (0, 1):
        assert results[0][k] == results[1][k]
    assert results[0][2] != results[1][2]

    def params(pack, k):
        return list(pack.members[k].loss.parameters())

    for k in (0, 1):
        assert all(
            torch.equal(a, b) for a, b in zip(params(packs[0], k), params(packs[1], k), strict=True)
        )
    assert not all(
        torch.equal(a, b) for a, b in zip(params(packs[0], 2), params(packs[1], 2), strict=True)
    )


#: How far a run made on another CPU may be from a committed record over its first 5
#: cycles. Measured against the record (made on the developers' AVX-512 machine): on an
#: AMD EPYC with AVX2 (and with ATEN_CPU_CAPABILITY=default there, which may leave MKL's
#: code paths as they were), the counts and success fractions were equal, the returns
#: within 1e-7 relative, the losses and diagnostics within 2.6e-5 relative, but for
#: variance_term_mean (a mean of terms near zero: 2.6e-4 relative, 4e-8 absolute beyond
#: 1e-4 relative). The tolerance is about 4x that; later cycles amplify the difference.
CROSS_CPU = {"rel": 1e-3, "abs": 1e-6}
#: Counts and the episodes' outcomes (fractions of 32 or of 32 episodes' successes) over
#: those cycles: equal across the CPUs measured; returns and losses are floats that drift.
EXACT_ACROSS_CPUS = ("cycle", "frames", "episodes", "cycle_success", "eval_success")


def test_seeds_1_is_the_run_made_before_packing_existed(tmp_path):
    # Today's trainer, seeds=1, on the committed study's config: its first 5 cycles
    # (evaluation at cycle 5) follow the record written before packing existed, on the
    # developers' CPU; on any other CPU to CROSS_CPU (float kernels differ, see above).
    record_dir = RESULTS / "env=panda_reach,seed=0,variant=evad"
    record = read_record_config(record_dir)
    cfg = {k: v for k, v in record.items() if k not in DERIVED_KEYS}
    cfg.update(seeds=1, cycles=5, progress=False, logger={"backend": "none"})
    trainer = VarianceTrainer(cfg, tmp_path)
    trainer.fit()
    committed = read_metrics(record_dir / "metrics.csv")[:5]
    for a, b in zip(comparable(trainer.metrics.rows), comparable(committed), strict=True):
        assert a.keys() <= b.keys()
        for key, value in a.items():
            if key in EXACT_ACROSS_CPUS:  # what the episodes did: the same on every CPU
                same_numbers({key: value}, {key: b[key]})
            else:
                assert value == pytest.approx(b[key], nan_ok=True, **CROSS_CPU), (a["cycle"], key)
    # On the CPU type (and torch, threads) that made tests/data/seeds1_reference, bit for bit:
    # a regression in the last bit of any number shows there.
    reference = ROOT / "tests" / "data" / "seeds1_reference"
    machine = json.loads((reference / "machine.json").read_text())
    here = {
        "cpu": cpu_model(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
    }
    ours = comparable(trainer.metrics.rows)
    same = comparable(read_metrics(reference / "metrics.csv"))
    if here == machine:
        for a, b in zip(ours, same, strict=True):
            same_numbers(a, b)
    else:  # another CPU: as against the committed record
        for a, b in zip(ours, same, strict=True):
            for key, value in a.items():
                assert value == pytest.approx(b[key], nan_ok=True, **CROSS_CPU), (a["cycle"], key)
    with (
        pytest.raises(ConfigError, match="a pack has seeds >= 2"),
        pytest.warns(DeprecationWarning),
    ):
        PackedPPOTrainer(make_cfg("seeds=1"), tmp_path / "p")  # the old name, for one release
    with pytest.warns(DeprecationWarning, match="VarianceTrainer"):
        PPOTrainer(make_cfg("variant=original"), tmp_path / "old_name")


# ---- the pack's own run: files, resume, a seed that fails --------------------------------
def _pack_cmd(job_dir, *overrides):
    return [
        sys.executable,
        str(ROOT / "examples" / "train.py"),
        *SMALL,
        *overrides,
        f"hydra.run.dir={job_dir}",
    ]


def test_kill_and_resume_of_a_pack_equals_uninterrupted(tmp_path):
    overrides = [
        "variant=noise",
        "seed=2",
        "seeds=2",
        "cycles=6",
        "ppo.frames_per_cycle=1024",
        "eval_every=2",
    ]
    reference = VarianceTrainer(make_cfg(*overrides), tmp_path / "ref")
    ref = reference.fit()
    job = tmp_path / "killed"
    ckpt = job / "checkpoints" / "pack.pt"
    kill_when_written(_pack_cmd(job, *overrides), ckpt, cwd=tmp_path)
    assert 1 <= load_checkpoint(ckpt)["cycle"] < 6
    resumed = VarianceTrainer(make_cfg(*overrides, "resume=true"), job)
    summaries = resumed.fit()
    for a, b in zip(summaries, ref, strict=True):
        same_summary(a, b)
    for s in (2, 3):
        rows = [
            comparable(read_metrics(seed_run_dir(d, s) / "metrics.csv"))
            for d in (job, tmp_path / "ref")
        ]
        for a, b in zip(*rows, strict=True):
            same_numbers(a, b)
    for m, n in zip(reference.members, resumed.members, strict=True):
        for a, b in zip(m.loss.parameters(), n.loss.parameters(), strict=True):
            assert torch.equal(a, b)
    # Each seed's checkpoint is a single run's: VarianceTrainer resumes it, with the pack's weights.
    alone = VarianceTrainer.from_checkpoint(seed_run_dir(job, 3) / "checkpoints" / "last.pt")
    for name, p in alone.loss.named_parameters():
        assert torch.equal(p, dict(resumed.members[1].loss.named_parameters())[name])
    assert alone.cfg.seed == 3 and alone.cycle == 6


def test_a_pack_checkpoint_with_one_adam_state_per_seed_tensor_resumes(tmp_path):
    # Packs wrote their optimizer before the stacked leaves as one Adam over every seed's own
    # tensors (seed k's tensor i at k * n + i, each its single run's state): such a checkpoint
    # restores to the same optimizer state as the leaves' own.
    pack = VarianceTrainer(make_cfg("variant=evad", "seed=1", "seeds=3", "cycles=2"), tmp_path)
    pack.fit()
    engine = pack.engine
    state = load_checkpoint(engine.pack_path)
    n = len(engine.names)
    old = {
        "state": {
            k * n + i: row
            for k in range(3)
            for i, row in engine.member_state(k)["optimizer"]["state"].items()
        },
        "param_groups": [{**state["optimizer"]["param_groups"][0], "params": list(range(3 * n))}],
    }
    engine.restore({**state, "optimizer": old})
    restored = engine.optim.state_dict()
    assert restored["param_groups"] == state["optimizer"]["param_groups"]
    assert restored["state"].keys() == state["optimizer"]["state"].keys()
    for i, saved in state["optimizer"]["state"].items():
        assert saved.keys() == restored["state"][i].keys()
        for key, value in saved.items():
            assert torch.equal(restored["state"][i][key], value), (i, key)
    wrong = {**old, "param_groups": [{**old["param_groups"][0], "params": list(range(2 * n))}]}
    with pytest.raises(ValueError, match="neither"):
        engine.restore({**state, "optimizer": wrong})


def test_an_optimizer_state_per_seed_tensor_converts_to_the_leaves_state():
    # The reference: one fused Adam over every seed's own tensors, as packs ran before the
    # leaves (seed k's tensor i at k * n + i), seed 1 stopped after 2 of 5 steps (its
    # tensors got no more gradients). Converted, the live seeds' rows are the leaves' own
    # Adam's state after the same steps (to rounding: vector lanes against a scalar tail);
    # the stopped seed's rows keep its state, and the step count is the live seeds'.
    import types

    seeds = (0, 1, 2)
    _, stacked = _stacked_pack(seeds)
    separate = [list(_Params(s).parameters()) for s in seeds]
    old = torch.optim.Adam([p for ps in separate for p in ps], lr=1e-3, eps=1e-5, fused=True)
    new = torch.optim.Adam(stacked.leaves, lr=1e-3, eps=1e-5, fused=True)
    for step in range(5):
        for k, s in enumerate(seeds):
            for p, g in zip(separate[k], _grads(step, s), strict=True):
                p.grad = None if (s == 1 and step >= 2) else g
        for i, leaf in enumerate(stacked.leaves):
            leaf.grad = torch.zeros_like(leaf)
            for k, s in enumerate(seeds):
                stacked.row(i, leaf.grad, k).copy_(_grads(step, s)[i])
        old.step()
        new.step()
    pack = types.SimpleNamespace(names=stacked.names, seeds=list(seeds), _stack=stacked)
    converted = SeedPack._stacked_optimizer(pack, old.state_dict())
    ours = new.state_dict()
    n = len(stacked.names)
    assert converted["param_groups"] == ours["param_groups"]
    for i, entry in ours["state"].items():
        assert float(converted["state"][i]["step"]) == float(entry["step"]) == 5.0
        for key in ("exp_avg", "exp_avg_sq"):
            for k in (0, 2):
                torch.testing.assert_close(
                    stacked.row(i, converted["state"][i][key], k),
                    stacked.row(i, entry[key], k),
                    rtol=1e-6,
                    atol=0,
                )
            assert torch.equal(
                stacked.row(i, converted["state"][i][key], 1), old.state_dict()["state"][n + i][key]
            )
    # Shapes not the leaves' (another row padding, a mangled file): refused, not misread.
    bad = {**ours, "state": {**ours["state"], 0: {**ours["state"][0], "exp_avg": torch.zeros(1)}}}
    with pytest.raises(ValueError, match="has shape"):
        SeedPack._stacked_optimizer(pack, bad)


def test_a_pack_killed_after_its_last_checkpoint_finishes_its_seeds_on_resume(tmp_path):
    cfg = ["variant=tv", "seed=0", "seeds=2"]
    VarianceTrainer(make_cfg(*cfg), tmp_path).fit()
    run = seed_run_dir(tmp_path, 1)
    before = (run / "summary.json").read_text()
    (run / "summary.json").unlink()  # as if killed between the pack's checkpoint and this
    (run / "checkpoints" / "last.pt").unlink()
    pack = VarianceTrainer(make_cfg(*cfg, "resume=true"), tmp_path)
    assert pack.run_state.status == "resume"
    summaries = pack.fit()
    assert [s["seed"] for s in summaries] == [0, 1]
    same_summary(json.loads((run / "summary.json").read_text()), json.loads(before))
    assert load_checkpoint(run / "checkpoints" / "last.pt")["cycle"] == 2
    again = VarianceTrainer(make_cfg(*cfg, "resume=true"), tmp_path)
    assert again.run_state.status == "complete" and len(again.fit()) == 2
    with pytest.raises(ConfigError, match="cannot be extended"):
        VarianceTrainer(make_cfg(*cfg, "resume=true", "cycles=3"), tmp_path)
    for s in (0, 1):  # killed again at the end, before any seed's files: the pack's rule
        (seed_run_dir(tmp_path, s) / "summary.json").unlink()
        (seed_run_dir(tmp_path, s) / "checkpoints" / "last.pt").unlink()
    with pytest.raises(ConfigError, match="cannot change it there"):
        VarianceTrainer(make_cfg(*cfg, "resume=true", "cycles=3"), tmp_path)
    with pytest.raises(CheckpointError, match="a pack's checkpoint"):
        VarianceTrainer.from_checkpoint(tmp_path / "checkpoints" / "pack.pt")


def test_pack_transforms_are_each_seeds_own(tmp_path):
    # The angorapy preset's normaliser (merged every step, raw reset inputs) and the reward
    # scaler, per row of the pack's env, against each seed's own env, step by step.
    cfg = make_cfg("ppo=angorapy", "num_envs=3", "ppo.frames_per_cycle=1536", "seed=6", "seeds=2")
    pack = VarianceTrainer(cfg, tmp_path / "pack")
    singles = [
        make_transformed_env(
            "PandaReachDense", 3, s, **env_options(dataclasses.replace(pack.cfg, seed=s), True)
        )
        for s in (6, 7)
    ]
    actions = torch.rand(60, 2, 3, 3, generator=torch.Generator().manual_seed(1)) * 2 - 1
    td = pack.env.reset()
    alone = [env.reset() for env in singles]
    for t in range(60):
        td.set("action", actions[t])
        td = pack.env.step_and_maybe_reset(td)[1]
        for k, env in enumerate(singles):
            alone[k].set("action", actions[t, k])
            alone[k] = env.step_and_maybe_reset(alone[k])[1]
            for key in ("policy_input", "policy_input_raw"):
                torch.testing.assert_close(td[k].get(key), alone[k].get(key), rtol=1e-6, atol=1e-6)
    rollout_reward = [env.transform[-1].moments.std(1e-8) for env in singles]
    scaler = pack.env.transform[-1].moments.std(1e-8)
    for k in range(2):
        torch.testing.assert_close(scaler[k], rollout_reward[k], rtol=1e-12, atol=0)


def test_a_seed_going_nan_stops_alone(tmp_path):
    pack = VarianceTrainer(make_cfg("variant=tv", "seed=0", "seeds=3", "cycles=4"), tmp_path)
    step = pack._loss_step

    def poisoned(params, batch):
        terms = step(params, batch)
        if pack.cycle == 2:
            bad = torch.tensor([1.0, float("nan"), 1.0])
            terms.set("loss_critic", terms.get("loss_critic") * bad)
        return terms

    pack.engine._loss_step = poisoned
    summaries = pack.fit()
    assert [s["seed"] for s in summaries] == [0, 2]
    failed = seed_run_dir(tmp_path, 1)
    assert "cycle 2: non-finite loss term 'loss_critic'" in (failed / "error.txt").read_text()
    stopped_summary = json.loads((failed / "summary.json").read_text())
    assert stopped_summary["complete"] is False and "cycle 2" in stopped_summary["stopped"]
    assert len(read_metrics(failed / "metrics.csv")) == 2
    assert load_checkpoint(failed / "checkpoints" / "last.pt")["cycle"] == 2  # the last good one
    for s in (0, 2):
        run = seed_run_dir(tmp_path, s)
        assert (run / "summary.json").is_file() and not (run / "error.txt").exists()
        assert len(read_metrics(run / "metrics.csv")) == 4
    stopped = pack.members[1]
    # Back to its last finite values (those of its last good checkpoint), and no step since:
    # its Adam moments went to zero with it, so its two cycles of zero gradients move nothing.
    saved = load_checkpoint(failed / "checkpoints" / "last.pt")["loss"]
    for name, p in stopped.loss.named_parameters():
        assert torch.equal(p, saved[name]), name
    assert pack.policy.frozen.tolist() == [False, True, False]


def test_a_seed_whose_parameters_go_nan_in_an_update_stops_alone(tmp_path):
    # Every loss stays finite: the last optimizer step of cycle 2 sends seed 1's first tensor
    # to NaN (an infinite gradient row: Adam's inf / inf). The check after the update, not the
    # loss check, stops the seed, back at its values of the update's start.
    cfg = make_cfg("variant=tv", "seed=0", "seeds=3", "cycles=4")
    pack = VarianceTrainer(cfg, tmp_path)
    engine = pack.engine
    per_cycle = cfg.ppo.epochs * (cfg.ppo.frames_per_cycle // cfg.ppo.minibatch_size)
    step, calls = engine.optim.step, []

    def poisoned(*args, **kwargs):
        calls.append(pack.cycle)
        if pack.cycle == 2 and calls.count(2) == per_cycle:
            engine._stack.row(0, engine._stack.leaves[0].grad, 1).fill_(float("inf"))
        return step(*args, **kwargs)

    engine.optim.step = poisoned
    summaries = pack.fit()
    assert calls.count(2) == per_cycle  # the poisoned step was the cycle's last
    assert [s["seed"] for s in summaries] == [0, 2]
    failed = seed_run_dir(tmp_path, 1)
    name = engine._stack.names[0]
    assert f"cycle 2: non-finite parameter {name!r}" in (failed / "error.txt").read_text()
    assert len(read_metrics(failed / "metrics.csv")) == 2
    saved = load_checkpoint(failed / "checkpoints" / "last.pt")
    assert saved["cycle"] == 2
    for n, p in pack.members[1].loss.named_parameters():
        assert torch.isfinite(p).all() and torch.equal(p, saved["loss"][n]), n
    for leaf in engine._stack.leaves:  # no NaN in the pack's optimizer state for it
        for key, value in engine.optim.state[leaf].items():
            assert key == "step" or torch.isfinite(value).all(), key
    for s in (0, 2):
        assert len(read_metrics(seed_run_dir(tmp_path, s) / "metrics.csv")) == 4
    assert pack.policy.frozen.tolist() == [False, True, False]


def test_packed_sweep_analyses_as_single_runs_and_reruns_skip(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "train.py"),
        "-m",
        *SMALL,
        "variant=original",
        "seed=0,2",
        "seeds=2",
        f"hydra.sweep.dir={sweep}",
    ]
    scripts.run(cmd, check=True, capture_output=True, cwd=tmp_path)
    runs, curves = collect_runs(sweep)
    assert sorted(runs["seed"].astype(int)) == [0, 1, 2, 3]
    assert set(runs["status"]) == {"complete"}
    assert sorted(d.split(",seed=")[-1] for d in runs["run_dir"]) == [
        "0,seeds=2,variant=original/seed=0",
        "0,seeds=2,variant=original/seed=1",
        "2,seeds=2,variant=original/seed=2",
        "2,seeds=2,variant=original/seed=3",
    ]
    assert len(curves) == 4 * 2
    metrics = next(sweep.glob("*seed=0,seeds=2,variant=original/seed=1/metrics.csv"))
    before = metrics.read_text()
    scripts.run(cmd, check=True, capture_output=True, cwd=tmp_path)  # complete: skipped
    assert metrics.read_text() == before
    # The committed records (no checkpoints) of a finished sweep: a re-run skips them too, so
    # a study split across machines continues from them.
    from torchrl_varcur.analysis.collect import export_records

    exported = tmp_path / "exported"
    export_records(sweep, exported)
    assert not list(exported.rglob("*.pt"))
    again = scripts.run(
        [*cmd[:-1], f"hydra.sweep.dir={exported}"], capture_output=True, text=True, cwd=tmp_path
    )
    assert again.returncode == 0, again.stderr[-2000:]
    assert not list(exported.rglob("*.pt"))  # nothing was trained again
    exported_metrics = next(exported.glob("*seed=0,seeds=2,variant=original/seed=1/metrics.csv"))
    assert exported_metrics.read_text() == before


def test_overlapping_packs_give_duplicates_not_second_observations(tmp_path):
    # seed=0,1 seeds=2 would train seed 1 twice, bit for bit the same: one observation.
    VarianceTrainer(make_cfg("seed=0", "seeds=2"), tmp_path / "a").fit()
    shutil.copytree(seed_run_dir(tmp_path / "a", 1), seed_run_dir(tmp_path / "b", 1))
    other = seed_run_dir(tmp_path / "c", 1)  # the same seed with another config is a run
    shutil.copytree(seed_run_dir(tmp_path / "a", 1), other)
    config = (other / "config.yaml").read_text()
    (other / "config.yaml").write_text(config.replace("cycles: 2\n", "cycles: 3\n"))
    runs, curves = collect_runs(tmp_path)
    assert sorted(zip(runs.run_dir, runs.status, strict=True)) == [
        ("a/seed=0", "complete"),
        ("a/seed=1", "complete"),
        ("b/seed=1", "duplicate"),
        ("c/seed=1", "complete"),
    ]
    assert "a/seed=1" in runs.set_index("run_dir").loc["b/seed=1", "error"]
    assert set(curves[curves.run_dir == "b/seed=1"].status) == {"duplicate"}


def test_pack_config_errors_come_before_any_env(tmp_path):
    with pytest.raises(ConfigError, match="seeds must be"):
        VarianceTrainer(make_cfg("seeds=0"), tmp_path)
    with pytest.raises(ConfigError, match="'rnd' cannot be packed"):
        VarianceTrainer(make_cfg("variant=rnd", "seeds=2"), tmp_path)
    with pytest.raises(ConfigError, match="entropy bonus with ppo.policy=tanh_normal"):
        VarianceTrainer(
            make_cfg("variant=original_entropy", "ppo.policy=tanh_normal", "seeds=2"), tmp_path
        )
    with pytest.raises(ConfigError, match="wandb cannot be packed"):
        VarianceTrainer(make_cfg("logger=wandb", "seeds=2"), tmp_path)
    with pytest.raises(ConfigError, match="nothing to resume"):
        VarianceTrainer(make_cfg("seeds=2", "resume=true"), tmp_path / "none")
    assert not (tmp_path / "none").exists()


def test_packed_as_run_models_are_packed_original_on_the_same_seeds(tmp_path):
    # The Table 1 study's control runs packs: in the thesis' form the variance term never
    # reaches the gradient, so a pack of evad, tv or noise is the pack of original, to the
    # bit, on Push under the thesis' preset (the signals' own columns aside)
    from torchrl_varcur.trainers import VarianceTrainer

    def fit(variant):
        cfg = make_cfg(
            "ppo=angorapy", "env=panda_push", "form=thesis_as_run", f"variant={variant}",
            "seed=2000", "seeds=2", "eval_every=2", "checkpoint_every=2",
        )  # fmt: skip
        trainer = VarianceTrainer(cfg, tmp_path / variant)
        trainer.fit()
        rows = [
            [{k: r[k] for k in BEHAVIOUR_COLUMNS} for r in run.metrics.rows] for run in trainer.runs
        ]
        actors = [[p.detach().clone() for p in run.actor.parameters()] for run in trainer.runs]
        return rows, actors

    rows, actors = fit("original")
    for variant in ("evad", "tv", "noise"):
        other_rows, other_actors = fit(variant)
        for mine, theirs in zip(rows, other_rows, strict=True):
            for a, b in zip(mine, theirs, strict=True):
                same_numbers(a, b)  # NaN (no evaluation that cycle) as NaN
        for mine, theirs in zip(actors, other_actors, strict=True):
            assert all(torch.equal(a, b) for a, b in zip(mine, theirs, strict=True)), variant


#: What a run did, as opposed to what its signal computed beside it.
BEHAVIOUR_COLUMNS = ("cycle_reward", "episodes", "eval_return", "eval_success", "loss_critic")
