"""The TensorDict estimators end to end against per-step loops, and their wiring from the variant table."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives.value import GAE

from torchrl_varcur.objectives import ClipPPOVarianceLoss
from torchrl_varcur.variance import PooledVarianceEstimator, make_variance_network
from torchrl_varcur.variance.functional import away_from_zero

from .test_loss import KW, make_actor_critic, make_rollout

OBS = 5


def _rollout(seed=0, B=3, T=24, p_done=0.15, p_term=0.5):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, T + 1, OBS, generator=g)
    done = torch.rand(B, T, 1, generator=g) < p_done
    return TensorDict(
        {
            "observation": obs[:, :-1],
            "next": {
                "observation": obs[:, 1:],
                "reward": torch.randn(B, T, 1, generator=g) * 2 - 1,
                "done": done,
                "terminated": done & (torch.rand(B, T, 1, generator=g) < p_term),
            },
        },
        [B, T],
        names=[None, "time"],
    )


def naive_pooled(td, net, decay, targets):
    """Eq. 10-11 and the network's targets (spec section 3), one step at a time (float64)."""
    with torch.no_grad():
        s_t, n_t = (
            x.double()
            for x in net(td.select("observation").copy()).select("var_pred", "count_pred").values()
        )
        s_1, n_1 = (
            x.double()
            for x in net(td["next"].select("observation").copy())
            .select("var_pred", "count_pred")
            .values()
        )
    r = td["next", "reward"].double()
    done = td["next", "done"]
    B, T = td.shape
    sigma = torch.zeros(B, T, dtype=torch.float64)
    counts = torch.zeros(B, T, dtype=torch.float64)
    variances = torch.zeros(B, T, dtype=torch.float64)
    for b in range(B):
        pool = torch.zeros(T, dtype=torch.float64)
        ends = []
        for t in range(T):
            e = t
            while e < T - 1 and not done[b, e]:
                e += 1
            ends.append(e)
            seg = r[b, t : e + 1, 0].numpy()
            v, n = float(np.var(seg)), e - t + 1
            # The episode ended here (terminated or truncated): nothing left to pool.
            S1, N1 = (0.0, 1.0) if done[b, t] else (float(s_1[b, t]), float(n_1[b, t]))
            St, Nt = float(s_t[b, t]), float(n_t[b, t])
            den = n + Nt + N1 - 3
            pool[t] = ((n - 1) * v + (Nt - 1) * St + (N1 - 1) * S1) / den if den > 0 else v
            if targets == "as_run":  # the thesis code: N_t1 = 1 at every done
                counts[b, t] = n + Nt + (1.0 if done[b, t] else float(n_1[b, t]))
            elif done[b, e]:  # revision 2: the episode ended at e, nothing to bootstrap
                counts[b, t], variances[b, t] = n, v
            else:  # the horizon cut it: pool with the predictions after e
                Se, Ne = float(s_1[b, e]), float(n_1[b, e])
                counts[b, t] = n + Ne
                den = n + Ne - 2
                variances[b, t] = ((n - 1) * v + (Ne - 1) * Se) / den if den > 0 else v
        for t in range(T):
            sigma[b, t] = sum(decay**l * pool[t + l] for l in range(ends[t] - t + 1))
    if targets == "as_run":
        variances = sigma
    return sigma, variances, counts


@pytest.mark.parametrize("targets", ["remaining", "as_run"])
@pytest.mark.parametrize("decay", [0.0, 0.99 * 0.95, 1.0])
def test_pooled_variance_estimator_end_to_end_against_a_per_step_loop(targets, decay):
    net = make_variance_network(["observation"], OBS, seed=3)
    td = _rollout()
    PooledVarianceEstimator(net, trace_decay=decay, targets=targets)(td)
    sigma, variances, counts = naive_pooled(td, net, decay, targets)
    close = {"rtol": 1e-5, "atol": 1e-5}
    torch.testing.assert_close(td["variance_bonus"][..., 0].double(), sigma, **close)
    torch.testing.assert_close(td["variance_target"][..., 0].double(), variances, **close)
    torch.testing.assert_close(td["count_target"][..., 0].double(), counts, **close)
    if targets == "remaining":  # revision 2 targets are not sigma_hat
        assert not torch.allclose(td["variance_target"], td["variance_bonus"])


@pytest.mark.parametrize("form", ["effective", "paper", "thesis_as_run"])
def test_the_variant_table_wires_trace_decay_targets_truncation_and_network_loss(form):
    actor, critic = make_actor_critic()
    as_run = form == "thesis_as_run"
    loss = ClipPPOVarianceLoss.from_variant(
        "evad", actor, critic, form=form, lmbda=0.9, kappa=0.8, **KW
    )
    estimator = loss.signal
    assert estimator.trace_decay == pytest.approx(0.8 * 0.9)
    assert estimator.targets == ("as_run" if as_run else "remaining")
    assert estimator.network_loss_type == ("clipped_half_mse" if as_run else "mse")
    assert loss.truncation_as_termination is as_run
    assert loss.network_loss_scale == ("c3" if as_run else "none")
    assert loss.division == ("signed_batch_mean" if as_run else "signed")
    tv = ClipPPOVarianceLoss.from_variant("tv", actor, critic, form=form, lmbda=0.9, kappa=0.8)
    assert tv.signal.trace_decay == pytest.approx(0.72 if as_run else 0.0)
    # The trace follows the lambda the value estimator is built with.
    tv.make_value_estimator(gamma=0.99, lmbda=0.5)
    assert tv.signal.trace_decay == pytest.approx(0.4 if as_run else 0.0)

    loss.make_value_estimator(gamma=0.99, lmbda=0.9)
    # Exactly the floats' product (GAE keeps lambda as float32: its bits must not leak in).
    assert estimator.trace_decay == 0.8 * 0.9
    td = make_rollout(actor)
    truncated_only = td["next", "done"] & ~td["next", "terminated"]
    assert truncated_only.any()
    flags = td["next", "terminated"].clone()
    loss.value_estimator(td)
    assert torch.equal(td["next", "terminated"], flags)  # the caller's flags are left alone
    # As-run, GAE saw time limits as terminations: the same advantage as GAE on such a copy.
    reference = td.clone().exclude(
        "advantage", "value_target", "state_value", ("next", "state_value")
    )
    if as_run:
        reference["next", "terminated"] = reference["next", "done"].clone()
    GAE(gamma=0.99, lmbda=0.9, value_network=critic)(reference)
    torch.testing.assert_close(td["advantage"], reference["advantage"], rtol=0, atol=0)
    flat = td.reshape(-1)
    out = loss(flat)
    base = estimator.network_loss(flat).mean()
    if as_run:
        mean_a = flat["advantage"].mean()
        if loss.normalize_advantage:
            a = flat["advantage"]
            mean_a = ((a - a.mean()) / a.std()).mean()
        expected = 0.06 * base / away_from_zero(mean_a, 0.1)
    else:
        expected = base
    torch.testing.assert_close(out["loss_variance_net"], expected, rtol=1e-5, atol=1e-6)
