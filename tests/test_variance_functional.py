"""The functional core against naive per-step loops (spec sections 2-4)."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torchrl_varcur.variance.functional import (
    DIVISIONS,
    discounted_segment_sum,
    pooled_variance,
    remaining_count,
    remaining_count_target,
    remaining_variance_target,
    return_variance_target,
    segment_end_index,
    segment_variance,
    variance_term,
)


def naive_end(done_row):
    T = len(done_row)
    ends = []
    for t in range(T):
        e = t
        while e < T - 1 and not done_row[e]:
            e += 1
        ends.append(e)
    return ends


def rows(x):
    """``[*B, T, 1]`` -> list of length-T numpy rows."""
    return x.reshape(-1, x.shape[-2]).numpy()


def naive_variance(r_row, d_row):
    ends = naive_end(d_row)
    v = [np.var(r_row[t : ends[t] + 1]) for t in range(len(r_row))]
    n = [ends[t] - t + 1 for t in range(len(r_row))]
    return np.array(v), np.array(n)


def naive_discounted(x_row, d_row, factor):
    ends = naive_end(d_row)
    return np.array(
        [sum(factor**l * x_row[t + l] for l in range(ends[t] - t + 1)) for t in range(len(x_row))]
    )


@st.composite
def rollouts(draw):
    batch = draw(st.sampled_from([(), (3,), (2, 3)]))
    T = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**31 - 1))
    p_done = draw(st.sampled_from([0.0, 0.1, 0.5, 1.0]))
    g = torch.Generator().manual_seed(seed)
    reward = torch.randn(*batch, T, 1, generator=g, dtype=torch.float64) * draw(
        st.sampled_from([1e-3, 1.0, 50.0])
    )
    reward = reward + draw(st.sampled_from([0.0, -1.0, 1e3]))
    done = torch.rand(*batch, T, 1, generator=g) < p_done
    return reward, done


@settings(max_examples=60, deadline=None)
@given(rollouts())
def test_segment_variance_matches_naive_loop(data):
    reward, done = data
    v, n = segment_variance(reward, done), remaining_count(done)
    assert v.shape == reward.shape and n.shape == reward.shape
    for rv, dv, vv, nv in zip(rows(reward), rows(done), rows(v), rows(n), strict=True):
        ref_v, ref_n = naive_variance(rv, dv)
        np.testing.assert_allclose(
            vv, ref_v, rtol=1e-7, atol=1e-9 * max(1.0, np.abs(rv).max() ** 2)
        )
        np.testing.assert_array_equal(nv, ref_n)


@settings(max_examples=60, deadline=None)
@given(rollouts(), st.sampled_from([0.0, 0.5, 0.99 * 0.95, 0.99, 1.0]))
def test_discounted_segment_sum_matches_naive_loop(data, factor):
    x, done = data
    y = discounted_segment_sum(x, done, factor)
    for xv, dv, yv in zip(rows(x), rows(done), rows(y), strict=True):
        np.testing.assert_allclose(yv, naive_discounted(xv, dv, factor), rtol=1e-9, atol=1e-9)


def test_time_dim_other_than_minus_two():
    reward = torch.randn(4, 17, 1, dtype=torch.float64)
    done = torch.rand(4, 17, 1) < 0.2
    v = segment_variance(reward, done)
    v_t = segment_variance(reward.transpose(0, 1), done.transpose(0, 1), time_dim=0)
    torch.testing.assert_close(v_t.transpose(0, 1), v)
    y = discounted_segment_sum(reward.squeeze(-1), done.squeeze(-1), 0.9, time_dim=-1)
    torch.testing.assert_close(y, discounted_segment_sum(reward, done, 0.9).squeeze(-1))


def test_hand_computed_segments():
    # Two segments: [1, 3 | done] and the horizon-cut tail [5, 5, 8].
    reward = torch.tensor([1.0, 3.0, 5.0, 5.0, 8.0])[:, None]
    done = torch.tensor([False, True, False, False, False])[:, None]
    v, n = segment_variance(reward, done), remaining_count(done)
    torch.testing.assert_close(v[:, 0], torch.tensor([1.0, 0.0, 2.0, 2.25, 0.0]))
    torch.testing.assert_close(n[:, 0], torch.tensor([2, 1, 3, 2, 1]))
    assert segment_end_index(done)[:, 0].tolist() == [1, 1, 4, 4, 4]
    y = discounted_segment_sum(reward, done, 0.5)
    torch.testing.assert_close(y[:, 0], torch.tensor([2.5, 3.0, 5 + 2.5 + 2.0, 5 + 4.0, 8.0]))
    # factor 0 returns x itself (reward2go's convolution would return zeros).
    torch.testing.assert_close(discounted_segment_sum(reward, done, 0.0), reward)


def test_float32_constant_large_reward_has_zero_variance():
    reward = torch.full((2, 50, 1), 1234.5678, dtype=torch.float32)
    v = segment_variance(reward, torch.zeros_like(reward, dtype=torch.bool))
    assert v.dtype == torch.float32 and (v == 0).all()


def _pool(n, v, s, N, s1, N1, ended):
    t = lambda x: torch.tensor([[float(x)]])  # noqa: E731
    return pooled_variance(t(v), t(n), t(s), t(N), t(s1), t(N1), torch.tensor([[ended]])).item()


def test_pooled_variance_hand_computed():
    # (n-1) v + (N-1) S + (N1-1) S1 over n + N + N1 - 3.
    assert _pool(4, 2.0, 1.0, 3, 0.5, 5, False) == pytest.approx((3 * 2 + 2 * 1 + 4 * 0.5) / 9)
    # The episode ended (terminated or truncated): (S_t1, N_t1) = (0, 1) whatever the
    # network says at the next state.
    assert _pool(1, 0.0, 2.0, 3, 7.0, 9, True) == pytest.approx((0 + 2 * 2.0 + 0) / 2)
    # Denominator <= 0 (n = N = N1 = 1): falls back to v.
    assert _pool(1, 0.25, 9.0, 1, 9.0, 1, False) == pytest.approx(0.25)
    # Count predictions below 1 (an untrained linear head) make it negative: still v.
    assert _pool(1, 0.5, 1.0, 0.2, 1.0, 0.3, False) == pytest.approx(0.5)


def test_count_target_fixed_point_is_remaining_length():
    # A network predicting the remaining episode length reproduces its own target.
    T, horizon_left = 10, 7
    done = torch.zeros(T, 1, dtype=torch.bool)
    done[3] = True  # the first episode ended at step 3 (terminated or truncated alike)
    n = remaining_count(done).float()
    # True remaining lengths: the first episode ends at 3; the second is cut by the horizon
    # at T-1 with `horizon_left` more steps to come after the cut.
    remaining = torch.tensor(
        [4, 3, 2, 1, *(k + horizon_left for k in range(6, 0, -1))], dtype=torch.float32
    )[:, None]
    next_count = torch.cat([remaining[1:], torch.tensor([[float(horizon_left)]])])
    target = remaining_count_target(n, next_count, done)
    torch.testing.assert_close(target, remaining)
    # Revision 2: an episode end never bootstraps, whatever the prediction after it.
    wild = next_count.clone()
    wild[3] = 1e6
    torch.testing.assert_close(remaining_count_target(n, wild, done), remaining)


def test_variance_target_hand_computed():
    # Rewards 1, 3 | 5, 9, 9 with the first episode ended at step 1, the second cut at 4.
    reward = torch.tensor([1.0, 3.0, 5.0, 9.0, 9.0])[:, None]
    done = torch.tensor([False, True, False, False, False])[:, None]
    v = segment_variance(reward, done)
    n = remaining_count(done).float()
    S1 = torch.full_like(reward, 123.0)  # ignored except after the cut (step 4)
    S1[4] = 2.0
    N1 = torch.full_like(reward, 50.0)
    N1[4] = 5.0
    target = remaining_variance_target(v, n, S1, N1, done)
    # Ended episode: v_t itself (population variance of 1, 3 and of 3).
    assert target[0].item() == pytest.approx(1.0) and target[1].item() == 0.0
    # Cut: [(n-1) v + (N_e1-1) S_e1] / (n + N_e1 - 2).
    v2 = np.var([5.0, 9.0, 9.0])
    assert target[2].item() == pytest.approx((2 * v2 + 4 * 2.0) / (3 + 5 - 2))
    assert target[3].item() == pytest.approx((1 * 0.0 + 4 * 2.0) / (2 + 5 - 2))
    assert target[4].item() == pytest.approx((0 + 4 * 2.0) / (1 + 5 - 2))
    # Denominator <= 0 (one reward left, a count prediction of 1): v_t.
    N1[4] = 1.0
    assert remaining_variance_target(v, n, S1, N1, done)[4].item() == 0.0


def naive_return_variance_target(x_row, j_row, d_row, term_row, g):
    ends = naive_end(d_row)
    out = []
    for t in range(len(x_row)):
        e = ends[t]
        y = sum(g**l * x_row[t + l] for l in range(e - t + 1))
        if not term_row[e]:  # truncated or cut by the horizon: bootstrap from J(s_{e+1})
            y += g ** (e - t + 1) * j_row[e]
        out.append(y)
    return np.array(out)


@settings(max_examples=40, deadline=None)
@given(rollouts(), st.sampled_from([0.0, 0.5, (0.99 * 0.95) ** 2, 1.0]))
def test_return_variance_target_matches_naive_loop(data, g):
    delta, done = data
    gen = torch.Generator().manual_seed(int(done.sum()))
    terminated = done & (torch.rand(done.shape, generator=gen) < 0.5)
    j_next = torch.rand(delta.shape, generator=gen, dtype=delta.dtype) * 3
    out = return_variance_target(delta**2, j_next, done, terminated, g)
    for o, x, j, d, te in zip(
        rows(out), rows(delta**2), rows(j_next), rows(done), rows(terminated), strict=True
    ):
        np.testing.assert_allclose(
            o, naive_return_variance_target(x, j, d, te, g), rtol=1e-9, atol=1e-9
        )


def test_division_factors():
    bonus = torch.tensor([1.0, 1.0, 1.0, 1.0, 2.0])[:, None]
    adv = torch.tensor([-2.0, -0.05, 0.0, 0.05, 4.0])[:, None]
    term, clamped = variance_term(bonus, adv, "signed", eps=0.1)
    torch.testing.assert_close(term[:, 0], torch.tensor([-0.5, -10.0, 10.0, 10.0, 0.5]))
    assert clamped.item() == pytest.approx(3 / 5)
    term, _ = variance_term(bonus, adv, "abs", eps=0.1)
    torch.testing.assert_close(term[:, 0], torch.tensor([0.5, 10.0, 10.0, 10.0, 0.5]))
    assert (term > 0).all()
    term, _ = variance_term(bonus, adv, "none")
    torch.testing.assert_close(term, bonus)
    # As-run: one scalar per minibatch, mean(sigma) / mean(A).
    term, clamped = variance_term(bonus, adv, "signed_batch_mean", eps=0.1)
    torch.testing.assert_close(term, torch.full_like(adv, (6 / 5) / (2.0 / 5)))
    assert clamped.item() == 0.0
    with pytest.raises(ValueError, match="division"):
        variance_term(bonus, adv, "log")


@pytest.mark.parametrize("division", DIVISIONS)
def test_division_per_seed_is_each_rows_own(division):
    # A pack's [K, B, 1] batch: each row's term and fraction are those of the row alone.
    gen = torch.Generator().manual_seed(0)
    bonus = torch.rand(3, 16, 1, generator=gen)
    adv = torch.randn(3, 16, 1, generator=gen) * torch.tensor([0.05, 1.0, 10.0])[:, None, None]
    adv[0, :9] = 0.01  # a row mostly clamped, another mean near zero
    adv[1] -= adv[1].mean()
    term, clamped = variance_term(bonus, adv, division, eps=0.1, seed_dims=1)
    assert term.shape == adv.shape and clamped.shape == (3,)
    for k in range(3):
        row_term, row_clamped = variance_term(bonus[k], adv[k], division, eps=0.1)
        torch.testing.assert_close(term[k], row_term)
        torch.testing.assert_close(clamped[k], row_clamped)
    with pytest.raises(ValueError, match="seed_dims"):
        variance_term(bonus, adv, division, seed_dims=2)


@pytest.mark.parametrize("division", ["signed", "abs", "signed_batch_mean"])
def test_division_is_finite_for_zero_advantages(division):
    term, clamped = variance_term(torch.rand(64, 1), torch.zeros(64, 1), division, eps=0.1)
    assert torch.isfinite(term).all() and term.abs().max() <= 10.0 + 1e-6
    assert clamped.item() == 1.0


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="share a shape"):
        segment_variance(torch.zeros(5, 1), torch.zeros(4, 1, dtype=torch.bool))
    with pytest.raises(ValueError, match="factor"):
        discounted_segment_sum(torch.zeros(5, 1), torch.zeros(5, 1, dtype=torch.bool), 1.5)
