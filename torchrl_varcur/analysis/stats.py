"""The thesis' statistics, one observation per run: one-way ANOVA, Tukey HSD, Table 1,
and — where group variances differ — Welch's ANOVA and Games-Howell.

ANOVA and Tukey HSD are statsmodels', the Brown-Forsythe test scipy's, Welch's ANOVA and
Games-Howell pingouin's (statsmodels has no Games-Howell).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm
from statsmodels.stats.multicomp import pairwise_tukeyhsd

try:
    import pingouin as pg
except ImportError as err:  # pragma: no cover - the analysis extra is not installed
    raise ImportError(
        "the sweep analysis needs pingouin: pip install 'torchrl_varcur[analysis]'"
    ) from err

from torchrl_varcur.errors import DegreesOfFreedomError  # noqa: E402 (after pingouin's check)

ALPHA = 0.05
TUKEY_COLUMNS = ["group1", "group2", "meandiff", "p_adj", "lower", "upper", "reject"]


def _groups(data: pd.DataFrame, value: str, group: str) -> dict[str, np.ndarray]:
    return {g: d[value].to_numpy(float) for g, d in data.groupby(group, sort=True)}


def one_way_anova(data: pd.DataFrame, value: str, group: str = "variant") -> dict:
    """One-way ANOVA of ``value ~ C(group)`` (statsmodels OLS + ``anova_lm``).

    Returns ``F``, ``p``, ``df_between`` and ``df_within``; checks that ``df_within`` equals
    the number of observations minus the number of groups (one observation per run). Where
    no group has any spread, F is NaN (all groups equal: undefined) or inf, not OLS's
    rounding noise.
    """
    data = data[[value, group]].dropna()
    n, k = len(data), data[group].nunique()
    if k < 2 or n <= k:
        return {"F": math.nan, "p": math.nan, "df_between": k - 1, "df_within": n - k}
    groups = _groups(data, value, group)
    if all(np.ptp(v) == 0 for v in groups.values()):
        # No spread within any group: the within sum of squares is exactly 0 (OLS would give
        # rounding noise for F). F is undefined if the groups are equal too, else infinite.
        equal = len({float(v[0]) for v in groups.values()}) == 1
        return {
            "F": math.nan if equal else math.inf,
            "p": math.nan if equal else 0.0,
            "df_between": k - 1,
            "df_within": n - k,
        }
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
    """p-value of the Brown-Forsythe (median-centred Levene) test of equal variances; NaN
    with fewer than 3 runs in a group (with 2, both deviations from the median are equal,
    the test's within-group spread is 0 and it would call any difference significant)."""
    groups = list(_groups(data.dropna(subset=[value]), value, group).values())
    if len(groups) < 2 or any(len(g) < 3 for g in groups) or all(np.ptp(g) == 0 for g in groups):
        return math.nan
    return float(sps.levene(*groups, center="median").pvalue)


def welch_anova(data: pd.DataFrame, value: str, group: str = "variant") -> dict:
    """Welch's heteroscedastic one-way ANOVA (pingouin's ``welch_anova``); NaN where its
    weights are undefined (fewer than 2 groups, a group of one run or of equal values)."""
    data = data[[value, group]].dropna()
    spread = data.groupby(group)[value].agg(["count", "var"])
    if len(spread) < 2 or (spread["count"] < 2).any() or (spread["var"] == 0).any():
        return {"F": math.nan, "p": math.nan, "df_between": math.nan, "df_within": math.nan}
    res = pg.welch_anova(data=data, dv=value, between=group).iloc[0]
    return {
        "F": float(res["F"]),
        "p": float(res["p_unc"]),
        "df_between": float(res["ddof1"]),
        "df_within": float(res["ddof2"]),
    }


def games_howell(
    data: pd.DataFrame, value: str, group: str = "variant", alpha: float = ALPHA
) -> pd.DataFrame:
    """Games-Howell pairwise comparisons (pingouin's ``pairwise_gameshowell``), in the columns
    of :func:`tukey_hsd` (``meandiff = mean(group2) - mean(group1)``, a ``1 - alpha`` interval
    from the studentized range at the pair's Welch-Satterthwaite df)."""
    data = data[[value, group]].dropna()
    k = data[group].nunique()
    if k < 2 or (data.groupby(group)[value].count() < 2).any():
        return pd.DataFrame(columns=TUKEY_COLUMNS)
    res = pg.pairwise_gameshowell(data=data, dv=value, between=group)
    diff = res["mean_B"] - res["mean_A"]
    # pingouin's se is sqrt(s1^2/n1 + s2^2/n2); the range statistic is sqrt(2) diff / se.
    half = sps.studentized_range.ppf(1 - alpha, k, res["df"]) * res["se"] / math.sqrt(2)
    out = pd.DataFrame(
        {
            "group1": res["A"],
            "group2": res["B"],
            "meandiff": diff,
            "p_adj": res["pval"],
            "lower": diff - half,
            "upper": diff + half,
            "reject": res["pval"] < alpha,
        }
    )
    return out.reset_index(drop=True)[TUKEY_COLUMNS]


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


def pseudo_replicated(
    curves: pd.DataFrame, done: pd.DataFrame, value: str = "cycle_reward", reference="original"
) -> dict[str, pd.DataFrame]:
    """The thesis' statistics, which are wrong: every cycle of every complete run taken as an
    observation of its variant (pseudo-replication: a run's cycles are not independent, so
    the residual df is runs x cycles - groups, not runs - groups, and p-values shrink).

    Per env: the one-way ANOVA and Tukey HSD of ``value`` over all cycles, and each variant's
    mean difference from ``reference`` (Table 1's form). Returned as ``anova_pseudo``,
    ``tukey_pseudo`` and ``table1_pseudo``; shown only to reproduce how the thesis got its
    p-values.
    """
    keep = curves[curves.run_dir.isin(set(done.run_dir))].dropna(subset=[value])
    anova, tukey, t1 = [], [], []
    for env, d in keep.groupby("env", sort=True):
        a = one_way_anova(d, value)
        anova.append({"env": env, "metric": value, **a, "observations": len(d)})
        tk = tukey_hsd(d, value)
        tukey.append(tk.assign(env=env, metric=value))
        t1.append(table1(d, tk, value, reference).assign(env=env, metric=value))
    frame = lambda rows: pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()  # noqa: E731
    return {
        "anova_pseudo": pd.DataFrame(anova),
        "tukey_pseudo": frame(tukey),
        "table1_pseudo": frame(t1),
    }
