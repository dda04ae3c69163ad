"""Robust aggregates of rliable (Agarwal et al., 2021), computed here.

Interquartile mean (IQM) with 95% bootstrap confidence intervals, the probability of
improvement ``P(X > Y) + P(X = Y) / 2`` of a variant over a reference, and performance
profiles (the fraction of runs scoring above each threshold).

Every aggregate is **per env** by default (one row per env and variant): raw scores of
different tasks are on different scales, and pooling them would let the task with the
widest range decide. ``pool_envs=True`` gives rliable's aggregate over tasks (runs
resampled within each env, the stratified bootstrap; the probability of improvement and
the profile averaged over envs), labelled ``env = POOLED``: meaningful only for scores
normalised to a common scale, as rliable assumes (e.g. a success rate in [0, 1] on every
task).

rliable itself is not a dependency: its release pins ``arch==7.2``, which needs
``pandas < 3``. ``tests/test_rliable_reference.py`` checks these functions against
rliable's own, run in a side environment that has it (``make rliable-env``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats as sps


def iqm(x: np.ndarray) -> float:
    """Mean of the middle 50% (``scipy.stats.trim_mean(x, 0.25)``)."""
    return float(sps.trim_mean(np.asarray(x, float), 0.25))


#: The ``env`` label of an aggregate pooled over envs (``pool_envs=True``).
POOLED = "all envs (pooled)"


def _cells(data: pd.DataFrame, value: str, pool_envs: bool):
    """``(env label, variant, strata)`` per aggregate: one stratum per env; per env, each env
    alone."""
    d = data.dropna(subset=[value])
    scopes = [(POOLED, d)] if pool_envs else list(d.groupby("env", sort=True))
    for env, scope in scopes:
        for variant, v in scope.groupby("variant", sort=True):
            yield env, variant, [g[value].to_numpy(float) for _, g in v.groupby("env", sort=True)]


def stratified_bootstrap_ci(
    strata: list[np.ndarray], statistic, reps: int, rng: np.random.Generator, level=0.95
):
    """Percentile CI of ``statistic(concatenated resample)``, resampling within each stratum."""
    boot = np.empty(reps)
    for b in range(reps):
        boot[b] = statistic(np.concatenate([s[rng.integers(0, len(s), len(s))] for s in strata]))
    tail = (1 - level) / 2 * 100
    return float(np.percentile(boot, tail)), float(np.percentile(boot, 100 - tail))


def iqm_table(
    data: pd.DataFrame, value: str, reps: int = 2000, seed: int = 0, *, pool_envs: bool = False
) -> pd.DataFrame:
    """Per env and variant: IQM of ``value`` over the runs, with a bootstrap 95% CI (pooled
    over envs with ``pool_envs``: rliable's stratified bootstrap)."""
    rng = np.random.default_rng(seed)
    rows = []
    for env, variant, strata in _cells(data, value, pool_envs):
        low, high = stratified_bootstrap_ci(strata, iqm, reps, rng)
        rows.append(
            {
                "env": env,
                "variant": variant,
                "metric": value,
                "iqm": iqm(np.concatenate(strata)),
                "ci_low": low,
                "ci_high": high,
                "runs": int(sum(map(len, strata))),
            }
        )
    return pd.DataFrame(rows)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """``P(X > Y) + 0.5 P(X = Y)`` over all pairs (the Mann-Whitney U statistic / (n m))."""
    x, y = np.asarray(x, float)[:, None], np.asarray(y, float)[None, :]
    return float(((x > y) + 0.5 * (x == y)).mean())


def improvement_table(
    data: pd.DataFrame,
    value: str,
    reference: str = "original",
    reps: int = 2000,
    seed: int = 0,
    *,
    pool_envs: bool = False,
) -> pd.DataFrame:
    """Per env and variant: probability of improvement over ``reference`` in that env, with a
    bootstrap 95% CI (with ``pool_envs``, rliable's mean over envs)."""
    rng = np.random.default_rng(seed)
    d = data.dropna(subset=[value])
    scopes = [(POOLED, d)] if pool_envs else list(d.groupby("env", sort=True))
    rows = []
    for scope_env, scope in scopes:
        for variant in sorted(set(scope.variant) - {reference}):
            pairs = []
            for _, e in scope.groupby("env", sort=True):
                x = e[e.variant == variant][value].to_numpy(float)
                y = e[e.variant == reference][value].to_numpy(float)
                if len(x) and len(y):
                    pairs.append((x, y))
            if pairs:
                rows.append(
                    _improvement_row(pairs, reps, rng)
                    | {
                        "env": scope_env,
                        "variant": variant,
                        "metric": value,
                        "reference": reference,
                    }
                )
    return pd.DataFrame(rows).reindex(
        columns=["env", "variant", "metric", "reference", "p_improvement", "ci_low", "ci_high"]
    )


def _improvement_row(pairs, reps: int, rng: np.random.Generator) -> dict:
    """rliable's probability of improvement averaged over ``pairs`` of (variant, reference)
    scores, one pair per env, with a percentile bootstrap 95% CI."""
    point = float(np.mean([probability_of_improvement(x, y) for x, y in pairs]))
    boot = np.empty(reps)
    for b in range(reps):
        boot[b] = np.mean(
            [
                probability_of_improvement(
                    x[rng.integers(0, len(x), len(x))], y[rng.integers(0, len(y), len(y))]
                )
                for x, y in pairs
            ]
        )
    return {
        "p_improvement": point,
        "ci_low": float(np.percentile(boot, 2.5)),
        "ci_high": float(np.percentile(boot, 97.5)),
    }


def performance_profile(
    data: pd.DataFrame, value: str, taus, reps: int = 2000, seed: int = 0, *, pool_envs=False
) -> pd.DataFrame:
    """Per env, variant and threshold ``tau``: the fraction of runs with ``value > tau``, with
    a bootstrap 95% CI (with ``pool_envs``, rliable's run-score distribution: averaged over
    envs, resampled within each)."""
    rng = np.random.default_rng(seed)
    taus = np.asarray(taus, float)

    def fraction_above(strata):
        return np.mean([(s[:, None] > taus[None, :]).mean(0) for s in strata], axis=0)

    rows = []
    for env, variant, strata in _cells(data, value, pool_envs):
        point = fraction_above(strata)
        boot = np.stack(
            [
                fraction_above([s[rng.integers(0, len(s), len(s))] for s in strata])
                for _ in range(reps)
            ]
        )
        low, high = np.percentile(boot, [2.5, 97.5], axis=0)
        rows += [
            {
                "env": env,
                "variant": variant,
                "metric": value,
                "tau": float(t),
                "fraction": float(f),
                "ci_low": float(lo),
                "ci_high": float(hi),
            }
            for t, f, lo, hi in zip(taus, point, low, high, strict=True)
        ]
    return pd.DataFrame(rows)
