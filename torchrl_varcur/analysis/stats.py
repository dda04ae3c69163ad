"""The thesis' statistics, one observation per run: one-way ANOVA, Tukey HSD, Table 1,
and — where group variances differ — Welch's ANOVA and Games-Howell.

ANOVA, Tukey HSD, Welch's ANOVA and Levene's test are statsmodels' / scipy's own.
Games-Howell is not in statsmodels; :func:`games_howell` implements it on scipy's
studentized-range distribution.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.multicomp import pairwise_tukeyhsd
from statsmodels.stats.oneway import anova_oneway

ALPHA = 0.05
TUKEY_COLUMNS = ["group1", "group2", "meandiff", "p_adj", "lower", "upper", "reject"]


class DegreesOfFreedomError(AssertionError):
    """The residual degrees of freedom are not runs minus groups: not one observation per run."""


def _groups(data: pd.DataFrame, value: str, group: str) -> dict[str, np.ndarray]:
    return {g: d[value].to_numpy(float) for g, d in data.groupby(group, sort=True)}


def one_way_anova(data: pd.DataFrame, value: str, group: str = "variant") -> dict:
    """One-way ANOVA of ``value ~ C(group)`` (statsmodels OLS + ``anova_lm``).

    Returns ``F``, ``p``, ``df_between`` and ``df_within``; checks that ``df_within`` equals
    the number of observations minus the number of groups (one observation per run).
    """
    data = data[[value, group]].dropna()
    n, k = len(data), data[group].nunique()
    if k < 2 or n <= k:
        return {"F": math.nan, "p": math.nan, "df_between": k - 1, "df_within": n - k}
    model = smf.ols(f"Q('{value}') ~ C(Q('{group}'))", data=data).fit()
    table = anova_lm(model, typ=1)
    df_between, df_within = table["df"].iloc[0], table["df"].iloc[-1]
    if int(df_within) != n - k:
        raise DegreesOfFreedomError(f"df_within = {df_within}, expected runs - groups = {n} - {k}")
    return {
        "F": float(table["F"].iloc[0]),
        "p": float(table["PR(>F)"].iloc[0]),
        "df_between": int(df_between),
        "df_within": int(df_within),
    }


def tukey_hsd(
    data: pd.DataFrame, value: str, group: str = "variant", alpha: float = ALPHA
) -> pd.DataFrame:
    """Tukey HSD over all pairs (statsmodels ``pairwise_tukeyhsd``), in the thesis' columns."""
    data = data[[value, group]].dropna()
    if data[group].nunique() < 2:
        return pd.DataFrame(columns=TUKEY_COLUMNS)
    res = pairwise_tukeyhsd(data[value].to_numpy(float), data[group].to_numpy(str), alpha=alpha)
    table = res.summary().data
    out = pd.DataFrame(table[1:], columns=table[0]).rename(columns={"p-adj": "p_adj"})
    out["reject"] = out["reject"].astype(bool)
    return out[TUKEY_COLUMNS]


def levene(data: pd.DataFrame, value: str, group: str = "variant") -> float:
    """p-value of the Brown-Forsythe (median-centred Levene) test of equal variances."""
    groups = [g for g in _groups(data.dropna(subset=[value]), value, group).values() if len(g) > 1]
    if len(groups) < 2 or all(np.ptp(g) == 0 for g in groups):
        return math.nan
    return float(sps.levene(*groups, center="median").pvalue)


def welch_anova(data: pd.DataFrame, value: str, group: str = "variant") -> dict:
    """Welch's heteroscedastic one-way ANOVA (statsmodels ``anova_oneway(use_var="unequal")``)."""
    data = data[[value, group]].dropna()
    if data[group].nunique() < 2:
        return {"F": math.nan, "p": math.nan, "df_between": math.nan, "df_within": math.nan}
    res = anova_oneway(data[value].to_numpy(float), data[group].to_numpy(str), use_var="unequal")
    df_num, df_denom = res.df
    return {
        "F": float(res.statistic),
        "p": float(res.pvalue),
        "df_between": float(df_num),
        "df_within": float(df_denom),
    }


def games_howell(
    data: pd.DataFrame, value: str, group: str = "variant", alpha: float = ALPHA
) -> pd.DataFrame:
    """Games-Howell pairwise comparisons (unequal variances and sizes).

    For groups i, j: ``se = sqrt(s_i^2/n_i + s_j^2/n_j)``, Welch-Satterthwaite ``df``,
    ``q = sqrt(2) |mean_j - mean_i| / se`` against the studentized range of ``k`` groups.
    Columns as :func:`tukey_hsd` (``meandiff = mean(group2) - mean(group1)``).
    """
    groups = _groups(data.dropna(subset=[value]), value, group)
    k = len(groups)
    rows = []
    for (g1, x1), (g2, x2) in itertools.combinations(groups.items(), 2):
        v1, v2 = x1.var(ddof=1) / len(x1), x2.var(ddof=1) / len(x2)
        diff = x2.mean() - x1.mean()
        se = math.sqrt(v1 + v2)
        if se == 0:
            p, half = (1.0 if diff == 0 else 0.0), 0.0
        else:
            df = (v1 + v2) ** 2 / (v1**2 / (len(x1) - 1) + v2**2 / (len(x2) - 1))
            p = float(sps.studentized_range.sf(math.sqrt(2) * abs(diff) / se, k, df))
            half = float(sps.studentized_range.ppf(1 - alpha, k, df)) * se / math.sqrt(2)
        rows.append([g1, g2, diff, min(p, 1.0), diff - half, diff + half, p < alpha])
    return pd.DataFrame(rows, columns=TUKEY_COLUMNS)


def table1(
    data: pd.DataFrame,
    tukey: pd.DataFrame,
    value: str = "best_iteration",
    reference: str = "original",
) -> pd.DataFrame:
    """The thesis' Table 1: each variant's mean difference from ``reference`` and whether Tukey HSD calls it significant."""
    means = data.groupby("variant")[value].mean()
    if reference not in means:
        return pd.DataFrame(columns=["variant", "meandiff", "p_adj", "significant"])
    rows = []
    for variant, mean in means.items():
        if variant == reference:
            continue
        pair = tukey[
            ((tukey.group1 == reference) & (tukey.group2 == variant))
            | ((tukey.group1 == variant) & (tukey.group2 == reference))
        ]
        p_adj = float(pair.p_adj.iloc[0]) if len(pair) else math.nan
        rows.append(
            {
                "variant": variant,
                "meandiff": float(mean - means[reference]),
                "p_adj": p_adj,
                "significant": bool(p_adj < ALPHA),
            }
        )
    return pd.DataFrame(rows)
