"""Functional core of the reward-variance signals (spec sections 2-4).

Conventions follow ``torchrl.objectives.value.functional``: tensors of shape ``[*B, T, F]``
with time at ``time_dim`` (default ``-2``); ``done`` marks the last step of an episode
(terminated or truncated). A *segment* is a maximal run of steps of one episode inside the
rollout: it ends at a ``done`` step or at the rollout's last step (the horizon cut).

Everything here is vectorised over batch and time, without a Python loop over steps.
Sums over segments use float64 internally and are cast back to the input dtype.
"""

from __future__ import annotations

import torch

__all__ = [
    "batch_mean",
    "DIVISIONS",
    "at_segment_end",
    "away_from_zero",
    "discounted_segment_sum",
    "pooled_variance",
    "remaining_count",
    "remaining_count_target",
    "remaining_variance_target",
    "return_variance_target",
    "segment_end_index",
    "segment_sum",
    "segment_variance",
    "standardize",
    "variance_term",
]

DIVISIONS = ("none", "signed", "abs", "signed_batch_mean")


def _to_time_last(x: torch.Tensor, time_dim: int) -> torch.Tensor:
    return x.movedim(time_dim, -1)


def _from_time_last(x: torch.Tensor, time_dim: int) -> torch.Tensor:
    return x.movedim(-1, time_dim)


def _check(x: torch.Tensor, done: torch.Tensor, time_dim: int) -> None:
    if x.shape != done.shape:
        raise ValueError(
            f"tensor and done must share a shape, got {tuple(x.shape)} and {tuple(done.shape)}"
        )
    if x.ndim < 2:
        raise ValueError("expected at least [T, F] tensors (time and a feature dim)")
    if x.shape[time_dim] == 0:
        raise ValueError("empty time dimension")


def segment_end_index(done: torch.Tensor, *, time_dim: int = -2) -> torch.Tensor:
    """Index ``e_t`` of the last step of the segment holding step ``t`` (``int64``, same shape).

    ``e_t = min{s >= t : done_s} ∪ {T - 1}``: a reverse running minimum, O(T).
    """
    d = _to_time_last(done.bool(), time_dim)
    T = d.shape[-1]
    idx = torch.arange(T, device=d.device).expand(d.shape)
    marked = torch.where(d, idx, torch.full_like(idx, T - 1))
    end = marked.flip(-1).cummin(-1).values.flip(-1)
    return _from_time_last(end, time_dim)


def _sum_to_end(x: torch.Tensor, end: torch.Tensor) -> torch.Tensor:
    # sum_{s=t}^{e_t} x_s = C_t - C_{e_t + 1}, with C_t = sum_{s >= t} x_s and C_T = 0 (time last).
    c = x.flip(-1).cumsum(-1).flip(-1)
    c = torch.cat([c, torch.zeros_like(c[..., :1])], -1)
    return c[..., :-1] - c.gather(-1, end + 1)


def _count_to_end(end: torch.Tensor) -> torch.Tensor:
    # n_t = e_t - t + 1 (time last).
    return end - torch.arange(end.shape[-1], device=end.device) + 1


def segment_sum(x: torch.Tensor, done: torch.Tensor, *, time_dim: int = -2) -> torch.Tensor:
    """Undiscounted sum of ``x`` from ``t`` to the segment's end: ``C_t - C_{e_t + 1}``, O(T)."""
    _check(x, done, time_dim)
    end = _to_time_last(segment_end_index(done, time_dim=time_dim), time_dim)
    out = _sum_to_end(_to_time_last(x, time_dim).double(), end)
    return _from_time_last(out, time_dim).to(x.dtype)


def discounted_segment_sum(
    x: torch.Tensor, done: torch.Tensor, factor: float, *, time_dim: int = -2
) -> torch.Tensor:
    """``y_t = sum_{l=0}^{e_t - t} factor^l x_{t+l}``: the discounted sum to the segment's end.

    ``factor = 1`` is :func:`segment_sum` (O(T)). Otherwise the linear recurrence
    ``y_t = x_t + factor (1 - done_t) y_{t+1}`` is solved by recursive doubling: ceil(log2 T)
    vectorised passes, exact (no truncated geometric series, unlike ``reward2go``'s
    convolution, which also returns zeros for ``factor = 0``).
    """
    _check(x, done, time_dim)
    if not 0.0 <= factor <= 1.0:
        raise ValueError(f"factor must be in [0, 1], got {factor}")
    if factor == 1.0:
        return segment_sum(x, done, time_dim=time_dim)
    y = _to_time_last(x, time_dim).double()
    a = factor * (~_to_time_last(done.bool(), time_dim)).double()
    T, shift = y.shape[-1], 1
    while shift < T:
        # After this pass y_t holds the sum over t .. t + 2*shift - 1 and a_t the product
        # of the links over that window (0 once it crosses a segment end).
        y = torch.cat([y[..., :-shift] + a[..., :-shift] * y[..., shift:], y[..., -shift:]], -1)
        a = torch.cat([a[..., :-shift] * a[..., shift:], torch.zeros_like(a[..., -shift:])], -1)
        shift *= 2
    return _from_time_last(y, time_dim).to(x.dtype)


def remaining_count(done: torch.Tensor, *, time_dim: int = -2) -> torch.Tensor:
    """``n_t = e_t - t + 1``: the rewards still to come in ``t``'s segment (int64)."""
    end = _to_time_last(segment_end_index(done, time_dim=time_dim), time_dim)
    return _from_time_last(_count_to_end(end), time_dim)


def segment_variance(
    reward: torch.Tensor, done: torch.Tensor, *, time_dim: int = -2
) -> torch.Tensor:
    """``v_t = Var(r_t .. r_e)``, population variance (ddof 0) of the segment's remaining rewards (spec section 2).

    Reverse cumulative sums of 1, r, r^2 reset at segment ends, O(T). The rewards are
    shifted by the segment's last reward first (variance is shift-invariant), which keeps
    ``E[r^2] - E[r]^2`` free of cancellation for large constant rewards. ``v_e = 0``.
    The counts ``n_t`` are :func:`remaining_count`.
    """
    _check(reward, done, time_dim)
    end = _to_time_last(segment_end_index(done, time_dim=time_dim), time_dim)
    r = _to_time_last(reward, time_dim).double()
    z = r - r.gather(-1, end)
    s1, s2 = _sum_to_end(z, end), _sum_to_end(z * z, end)
    n = _count_to_end(end).double()
    mean = s1 / n
    var = (s2 / n - mean * mean).clamp_min(0.0)
    return _from_time_last(var, time_dim).to(reward.dtype)


def at_segment_end(x: torch.Tensor, done: torch.Tensor, *, time_dim: int = -2) -> torch.Tensor:
    """``x_{e_t}``: the value of ``x`` at the last step of ``t``'s segment, broadcast to every step."""
    _check(x, done, time_dim)
    end = _to_time_last(segment_end_index(done, time_dim=time_dim), time_dim)
    return _from_time_last(_to_time_last(x, time_dim).gather(-1, end), time_dim)


def pooled_variance(
    v: torch.Tensor,
    n: torch.Tensor,
    var_pred: torch.Tensor,
    count_pred: torch.Tensor,
    next_var_pred: torch.Tensor,
    next_count_pred: torch.Tensor,
    episode_end: torch.Tensor,
) -> torch.Tensor:
    """Eq. 11: pooled variance of the segment's remaining rewards and two predictions.

    ``pool = [(n-1) v + (N_t-1) S_t + (N_t1-1) S_t1] / (n + N_t + N_t1 - 3)``, with
    ``(S_t1, N_t1)`` the predictions at ``("next", observation)``, replaced by ``(0, 1)``
    where the episode ended (``episode_end``: the rollout's ``done``, terminated or truncated;
    spec section 3, revision 2); ``pool = v`` where the denominator is not positive.
    """
    episode_end = episode_end.bool()
    s1 = torch.where(episode_end, torch.zeros_like(next_var_pred), next_var_pred)
    n1 = torch.where(episode_end, torch.ones_like(next_count_pred), next_count_pred)
    return _pool(v, n, (var_pred, count_pred), (s1, n1))


def _pool(v, n, *predictions) -> torch.Tensor:
    # [(n-1) v + sum_k (N_k-1) S_k] / (n + sum_k N_k - 1 - K); v where that is not positive.
    num, den = (n - 1) * v, n - 1
    for var, count in predictions:
        num = num + (count - 1) * var
        den = den + count - 1
    positive = den > 0
    return torch.where(positive, num / torch.where(positive, den, torch.ones_like(den)), v)


def remaining_count_target(
    n: torch.Tensor, next_count_pred: torch.Tensor, done: torch.Tensor, *, time_dim: int = -2
) -> torch.Tensor:
    """Count target ``n_t + (1 - end_e) N(s_{e+1})``: the remaining episode length (spec section 3).

    ``end_e`` is the segment's last ``done``: the count bootstraps from the prediction after
    the segment's last step ``e`` only where the rollout's horizon cut the episode, so every
    chain of bootstraps ends within one episode and the target has a fixed point.
    """
    tail = torch.where(done.bool(), torch.zeros_like(next_count_pred), next_count_pred)
    return n + at_segment_end(tail, done, time_dim=time_dim)


def remaining_variance_target(
    v: torch.Tensor,
    n: torch.Tensor,
    next_var_pred: torch.Tensor,
    next_count_pred: torch.Tensor,
    done: torch.Tensor,
    *,
    time_dim: int = -2,
) -> torch.Tensor:
    """Variance target: ``v_t`` where the episode ended at the segment's end ``e``; at a horizon
    cut ``[(n_t-1) v_t + (N_e1-1) S_e1] / (n_t + N_e1 - 2)`` (``v_t`` where that denominator
    is not positive), with ``(S_e1, N_e1)`` the predictions after ``e`` (spec section 3,
    revision 2). Its fixed point is the population variance of the remaining rewards where
    no cut intervenes; across a cut it pools the two pieces' variances without the gap
    between their means, as eq. 11 does.
    """
    ended = at_segment_end(done.bool(), done, time_dim=time_dim)
    s1 = at_segment_end(next_var_pred, done, time_dim=time_dim)
    n1 = at_segment_end(next_count_pred, done, time_dim=time_dim)
    return torch.where(ended, v, _pool(v, n, (s1, n1)))


def return_variance_target(
    meta_reward: torch.Tensor,
    next_pred: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
    meta_discount: float,
    *,
    time_dim: int = -2,
) -> torch.Tensor:
    """``sum_{l=0}^{e-t} g^l x_{t+l} + g^(e-t+1) (1 - terminated_e) J(s_{e+1})``, ``g`` the
    meta-discount: the TD-variance target of Sherstan et al. (2018) with meta-reward
    ``x = delta^2`` and ``g = (gamma lmbda)^2`` (spec section 10), vectorised (one
    :func:`discounted_segment_sum`: ceil(log2 T) passes, no loop over steps).

    The bootstrap ``g J(s_{e+1})`` is added to the meta-reward at the segment's last step
    where the episode was truncated or cut by the horizon (0 where it terminated), so that
    one :func:`discounted_segment_sum` carries it back with the right power of ``g``.
    """
    _check(meta_reward, done, time_dim)
    last = _from_time_last(_segment_last(_to_time_last(done.bool(), time_dim)), time_dim)
    live = ~terminated.bool()
    bootstrap = torch.where(last & live, meta_discount * next_pred, torch.zeros_like(next_pred))
    return discounted_segment_sum(meta_reward + bootstrap, done, meta_discount, time_dim=time_dim)


def _segment_last(done: torch.Tensor) -> torch.Tensor:
    # The last step of each segment (time last): a done, or the rollout's last step.
    last = done.clone()
    last[..., -1] = True
    return last


def away_from_zero(x: torch.Tensor, eps: float) -> torch.Tensor:
    """``sign(x) * max(|x|, eps)`` with ``sign(0) = +1``: the eq. 12 division guard."""
    sign = torch.where(x < 0, -torch.ones_like(x), torch.ones_like(x))
    return sign * x.abs().clamp_min(eps)


def variance_term(
    bonus: torch.Tensor,
    advantage: torch.Tensor,
    division: str = "none",
    eps: float = 0.1,
    *,
    seed_dims: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``sigma_hat * factor`` of eq. 12 and the fraction of guarded divisions (spec section 4).

    ``none``: ``sigma``; ``signed``: ``sigma / (sign(A) max(|A|, eps))``; ``abs``:
    ``sigma / max(|A|, eps)``; ``signed_batch_mean``: the scalar
    ``mean(sigma) / (sign(mean A) max(|mean A|, eps))`` broadcast to ``A``'s shape.
    ``bonus`` and ``advantage`` must have the same shape: a ``[N]`` bonus against a
    ``[N, 1]`` advantage would broadcast to ``[N, N]``. ``seed_dims=1`` (a pack's ``[K, ...]``
    batch): the batch means and the fraction are taken per leading row, the fraction ``[K]``.
    """
    if division not in DIVISIONS:
        raise ValueError(f"division must be one of {DIVISIONS}, got {division!r}")
    if bonus.shape != advantage.shape:
        raise ValueError(
            f"variance_bonus has shape {tuple(bonus.shape)} where the advantage has "
            f"{tuple(advantage.shape)}: they must match (no broadcasting)"
        )
    if seed_dims not in (0, 1):
        raise ValueError(f"seed_dims must be 0 or 1, got {seed_dims!r}")
    bonus = bonus.detach()
    advantage = advantage.detach()
    if division == "none":
        zeros = advantage.shape[:seed_dims]
        return bonus, torch.zeros(zeros, dtype=bonus.dtype, device=bonus.device)
    if division == "signed_batch_mean":
        mean_a = batch_mean(advantage, seed_dims)
        term = (batch_mean(bonus, seed_dims) / away_from_zero(mean_a, eps)).expand_as(advantage)
        return term, (mean_a.abs() < eps).to(bonus.dtype).reshape(advantage.shape[:seed_dims])
    clamped = batch_mean((advantage.abs() < eps).to(bonus.dtype), seed_dims)
    denom = (
        away_from_zero(advantage, eps) if division == "signed" else advantage.abs().clamp_min(eps)
    )
    return bonus / denom, clamped.reshape(advantage.shape[:seed_dims])


def batch_mean(x: torch.Tensor, seed_dims: int = 0) -> torch.Tensor:
    """``x.mean()`` (``seed_dims=0``), or per leading row, keeping ``x``'s number of dims
    (``seed_dims=1``: ``[K, ...] -> [K, 1, ..., 1]``)."""
    if seed_dims == 0:
        return x.mean()
    return x.mean(dim=tuple(range(seed_dims, x.ndim)), keepdim=True)


def standardize(
    x: torch.Tensor, *, exclude_dims: tuple[int, ...] = (), eps: float = 1e-5
) -> torch.Tensor:
    """``(x - mean) / max(std, eps)`` over every dimension but ``exclude_dims`` (unbiased std,
    as ``torch.std``); e.g. per worker on ``[N, T, 1]`` advantages with ``exclude_dims=(0,)``."""
    excluded = {d % x.ndim for d in exclude_dims}
    dims = tuple(d for d in range(x.ndim) if d not in excluded)
    if not dims:
        raise ValueError(f"exclude_dims {exclude_dims} leaves no dimension to standardise over")
    mean = x.mean(dim=dims, keepdim=True)
    std = x.std(dim=dims, keepdim=True)
    return (x - mean) / std.clamp_min(eps)
