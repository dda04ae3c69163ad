"""The variance networks' targets have the fixed points they are meant to (spec sections 3, 10).

Each test fits a free per-state table to the targets, iterates, and compares with an
independent reference: backward induction for Estimated Variance's revision-2 targets; a
closed form, itself checked against the Monte-Carlo variance of lambda-returns, for TD
return variance (Sherstan et al. 2018).
"""

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.objectives.value import GAE

from torchrl_varcur.objectives import WithVarianceSignal
from torchrl_varcur.variance import PooledVarianceEstimator, TDVarianceEstimator


class Table(nn.Module):
    """A free per-state table: ``state -> columns``, the 'network' a fit sets exactly."""

    def __init__(self, *columns: torch.Tensor):
        super().__init__()
        self.columns = [c.clone().double() for c in columns]

    def forward(self, state):
        out = tuple(c[state.squeeze(-1)].unsqueeze(-1) for c in self.columns)
        return out if len(out) > 1 else out[0]


def group_mean(values: torch.Tensor, state: torch.Tensor, size: int, geometric=False):
    x, s = values.reshape(-1).double(), state.reshape(-1)
    x = x.log() if geometric else x
    out = torch.zeros(size, dtype=torch.float64).index_add_(0, s, x)
    out = out / torch.bincount(s, minlength=size).double()
    return out.exp() if geometric else out


# ---- Estimated Variance: episodes that end only by the time limit -------------------------
L, T = 12, 5  # episode length (time limit), rollout length: the cuts fall at every phase
REWARD = torch.tensor([2 * math.sin(k) + 0.3 * k for k in range(L)], dtype=torch.float64)


def ev_stream(T=T):
    """lcm(L, T) steps cut into rollouts of T: every (state, phase) pair once."""
    steps = math.lcm(L, T)
    k = torch.arange(steps) % L
    rows = steps // T
    k = k.reshape(rows, T, 1)
    done = k == L - 1  # truncated by the time limit: done, not terminated
    return TensorDict(
        {
            "state": k,
            "next": {
                "state": (k + 1) % L,
                "reward": REWARD[k],
                "done": done,
                "terminated": torch.zeros_like(done),
            },
        },
        [rows, T],
        names=[None, "time"],
    )


def reference_fixed_point():
    """Backward induction: a target at state k depends only on states after k."""
    S, N = np.zeros(L), np.zeros(L)
    for k in range(L - 1, -1, -1):
        targets = []
        for p in range(T):  # k sits at position p of its rollout in one of the phases
            e = min(L - 1, k + (T - 1 - p))
            v, n = float(np.var(REWARD[k : e + 1].numpy())), e - k + 1
            if e == L - 1:  # the episode ended inside the rollout
                targets.append(v)
            else:  # cut: pool with the fixed point after e
                den = n + N[e + 1] - 2
                targets.append(((n - 1) * v + (N[e + 1] - 1) * S[e + 1]) / den if den > 0 else v)
        S[k], N[k] = np.mean(targets), L - k
    return S, N


def iterate_ev(targets: str, iterations: int, rollout_length=T):
    table = Table(torch.full((L,), 3.0), torch.full((L,), 2.0))
    net = TensorDictModule(table, in_keys=["state"], out_keys=["var_pred", "count_pred"])
    estimator = PooledVarianceEstimator(net, kappa=0.99, lmbda=0.95, targets=targets)
    history = []
    for _ in range(iterations):
        td = estimator(ev_stream(rollout_length))
        table.columns = [
            group_mean(td["variance_target"], td["state"], L),
            group_mean(td["count_target"], td["state"], L, geometric=True),
        ]
        history.append([c.clone() for c in table.columns])
    return history


def test_ev_revision_2_targets_reach_their_fixed_point_on_time_limited_episodes():
    history = iterate_ev("remaining", L + 2)
    S, N = history[-1]
    S_ref, N_ref = reference_fixed_point()
    # Every chain of bootstraps ends within one episode: exact after at most L refits.
    np.testing.assert_allclose(N.numpy(), N_ref, rtol=1e-12)
    np.testing.assert_allclose(S.numpy(), S_ref, rtol=1e-10, atol=1e-12)
    for a, b in zip(history[-2], history[-1], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    # The pooled variance stays on the scale of the rewards' own variance; eq. 11's pooling
    # leaves out the gap between the pieces' means, so across cuts it sits below the
    # variance of the remaining rewards (here 0.49-0.80 x of it).
    remaining = np.array([np.var(REWARD[k:].numpy()) for k in range(L)])
    ratio = S.numpy()[:-1] / remaining[:-1]
    assert S[L - 1].item() == 0.0 and (ratio > 0.3).all() and (ratio < 1.0).all()


def test_ev_revision_2_targets_are_the_remaining_variance_where_no_cut_intervenes():
    # Rollouts aligned with the episodes: every segment reaches its episode's end, and the
    # fixed point is the population variance of the rewards still to come, known exactly.
    S, N = iterate_ev("remaining", 2, rollout_length=L)[-1]
    remaining = [float(np.var(REWARD[k:].numpy())) for k in range(L)]
    np.testing.assert_allclose(S.numpy(), remaining, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(N.numpy(), L - np.arange(L), rtol=1e-12)


def test_ev_as_run_targets_diverge_on_the_same_episodes():
    history = iterate_ev("as_run", 12)
    counts = torch.stack([h[1][0] for h in history])
    variances = torch.stack([h[0].mean() for h in history])
    # The count grows by about an episode's worth per refit; the variance grows with it.
    assert (counts.diff() > 0).all() and counts[-1] > 5 * L
    assert (variances.diff() > 0).all() and variances[-1] > 5 * variances[0]


# ---- TD return variance on a small random Markov reward process -------------------------
GAMMA, LMBDA = 0.9, 0.8


def random_mrp(seed=0, n=4):
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.ones(n), size=n)
    p_term = rng.uniform(0.1, 0.3, size=n)
    mu, sigma = rng.normal(0, 1, size=n), rng.uniform(0.2, 1.0, size=n)
    live = (1 - p_term)[:, None] * P  # continue to s'
    V = np.linalg.solve(np.eye(n) - GAMMA * live, mu)
    # E[delta^2 | s] with the true V: reward noise plus the squared mean TD errors.
    m = sigma**2 + (live * (mu[:, None] + GAMMA * V[None, :] - V[:, None]) ** 2).sum(1)
    m += p_term * (mu - V) ** 2
    J = np.linalg.solve(np.eye(n) - (GAMMA * LMBDA) ** 2 * live, m)
    return P, p_term, mu, sigma, V, J


def simulate(P, p_term, mu, sigma, start, steps, rng):
    """``steps`` transitions of ``len(start)`` parallel copies, resetting after termination."""
    n, B = len(mu), len(start)
    s = np.array(start)
    states, rewards, terms, nexts = [], [], [], []
    for _ in range(steps):
        r = mu[s] + sigma[s] * rng.standard_normal(B)
        term = rng.random(B) < p_term[s]
        nxt = np.array([rng.choice(n, p=P[i]) for i in s])
        states.append(s), rewards.append(r), terms.append(term), nexts.append(nxt)
        s = np.where(term, rng.integers(0, n, size=B), nxt)
    return [np.stack(x, 1) for x in (states, rewards, terms, nexts)]


def test_closed_form_is_the_monte_carlo_variance_of_lambda_returns():
    P, p_term, mu, sigma, V, J = random_mrp()
    rng = np.random.default_rng(1)
    n = len(mu)
    for s0 in range(n):
        B, H = 20_000, 120  # survival to H: at most 0.9^120 ~ 3e-6
        s = np.full(B, s0)
        alive = np.ones(B, bool)
        rs, vs_next, lives = [], [], []
        for _ in range(H):
            r = mu[s] + sigma[s] * rng.standard_normal(B)
            term = rng.random(B) < p_term[s]
            nxt = (P[s].cumsum(1) > rng.random(B)[:, None]).argmax(1)
            rs.append(np.where(alive, r, 0.0))
            lives.append(alive & ~term)
            vs_next.append(V[nxt])
            alive, s = alive & ~term, nxt
        G = np.zeros(B)  # G^l_t = r_t + gamma (1 - term) [(1 - l) V(s') + l G^l_{t+1}]
        for t in range(H - 1, -1, -1):
            G = rs[t] + GAMMA * lives[t] * ((1 - LMBDA) * vs_next[t] + LMBDA * G)
        assert G.mean() == pytest.approx(V[s0], abs=4 * G.std() / math.sqrt(B))
        assert G.var() == pytest.approx(J[s0], rel=0.05)


def test_tabular_td_variance_converges_to_the_lambda_return_variance():
    P, p_term, mu, sigma, V, J = random_mrp()
    rng = np.random.default_rng(2)
    n, B, steps = len(mu), 512, 40
    states, rewards, terms, nexts = simulate(
        P, p_term, mu, sigma, rng.integers(0, n, B), steps, rng
    )
    done = torch.as_tensor(terms)[..., None]  # no time limit: every done a termination

    def as_t(x, dtype):
        return torch.as_tensor(x, dtype=dtype)[..., None]

    rollout = TensorDict(
        {
            "state": as_t(states, torch.long),
            "next": {
                "state": as_t(nexts, torch.long),
                "reward": as_t(rewards, torch.float64),
                "done": done,
                "terminated": done.clone(),
            },
        },
        [B, steps],
        names=[None, "time"],
    )
    critic = TensorDictModule(
        Table(torch.as_tensor(V)), in_keys=["state"], out_keys=["state_value"]
    )
    j_table = Table(torch.zeros(n))
    signal = TDVarianceEstimator(
        TensorDictModule(j_table, in_keys=["state"], out_keys=["return_variance"]),
        gamma=GAMMA,
        lmbda=LMBDA,
    )
    estimator = WithVarianceSignal(
        GAE(gamma=GAMMA, lmbda=LMBDA, value_network=critic, differentiable=False), signal
    )
    for _ in range(40):
        used = j_table.columns[0]
        td = estimator(rollout.clone())
        j_table.columns = [group_mean(td["variance_target"], td["state"], n)]
    # The TD error the value estimator wrote is the critic's: r + gamma (1 - term) V' - V.
    expected = rewards + GAMMA * (1 - terms) * V[nexts] - V[states]
    np.testing.assert_allclose(td["td_error"][..., 0].numpy(), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(j_table.columns[0].numpy(), J, rtol=0.06)
    # sigma_hat is J (as it was during the estimate) at the visited states.
    torch.testing.assert_close(td["variance_bonus"], used[td["state"]], rtol=0, atol=0)
