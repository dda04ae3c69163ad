"""Robust aggregates of rliable (Agarwal et al., 2021), computed here.

Interquartile mean (IQM) with 95% stratified bootstrap confidence intervals (runs are
resampled with replacement within each environment), the probability of improvement
``P(X > Y) + P(X = Y) / 2`` of a variant over a reference, averaged over environments, and
performance profiles (the fraction of runs scoring above each threshold).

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


def _strata(data: pd.DataFrame, value: str, variant: str) -> list[np.ndarray]:
    d = data[data.variant == variant].dropna(subset=[value])
    return [g[value].to_numpy(float) for _, g in d.groupby("env", sort=True)]


def stratified_bootstrap_ci(
    strata: list[np.ndarray], statistic, reps: int, rng: np.random.Generator, level=0.95
):
    """Percentile CI of ``statistic(concatenated resample)``, resampling within each stratum."""
    boot = np.empty(reps)
    for b in range(reps):
        boot[b] = statistic(np.concatenate([s[rng.integers(0, len(s), len(s))] for s in strata]))
    tail = (1 - level) / 2 * 100
    return float(np.percentile(boot, tail)), float(np.percentile(boot, 100 - tail))


def iqm_table(data: pd.DataFrame, value: str, reps: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Per variant: IQM of ``value`` over all runs and envs, with a stratified bootstrap 95% CI."""
    rng = np.random.default_rng(seed)
    rows = []
    for variant in sorted(data.variant.unique()):
        strata = _strata(data, value, variant)
        if not strata:
            continue
        low, high = stratified_bootstrap_ci(strata, iqm, reps, rng)
        rows.append(
            {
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
    data: pd.DataFrame, value: str, reference: str = "original", reps: int = 2000, seed: int = 0
) -> pd.DataFrame:
    """Per variant: probability of improvement over ``reference`` (mean over envs), bootstrap 95% CI."""
    rng = np.random.default_rng(seed)
    envs = sorted(data.env.unique())
    rows = []
    for variant in sorted(set(data.variant) - {reference}):
        pairs = []
        for env in envs:
            d = data[data.env == env].dropna(subset=[value])
            x, y = (
                d[d.variant == variant][value].to_numpy(float),
                d[d.variant == reference][value].to_numpy(float),
            )
            if len(x) and len(y):
                pairs.append((x, y))
        if not pairs:
            continue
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
        rows.append(
            {
                "variant": variant,
                "metric": value,
                "reference": reference,
                "p_improvement": point,
                "ci_low": float(np.percentile(boot, 2.5)),
                "ci_high": float(np.percentile(boot, 97.5)),
            }
        )
    return pd.DataFrame(rows)


def performance_profile(
    data: pd.DataFrame, value: str, taus, reps: int = 2000, seed: int = 0
) -> pd.DataFrame:
    """Per variant and threshold ``tau``: the fraction of runs with ``value > tau`` (averaged
    over environments, as rliable's run-score distribution), with a stratified bootstrap 95% CI."""
    rng = np.random.default_rng(seed)
    taus = np.asarray(taus, float)

    def fraction_above(strata):
        return np.mean([(s[:, None] > taus[None, :]).mean(0) for s in strata], axis=0)

    rows = []
    for variant in sorted(data.variant.unique()):
        strata = _strata(data, value, variant)
        if not strata:
            continue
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
