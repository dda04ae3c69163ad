"""Outcomes as proportions of runs: how many runs of each variant solved the task or ended
trapped at the decoy, tested against ``original`` (Fisher's exact test) and across all
variants (chi-square), one observation per run (spec section 11)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats as sps
from statsmodels.stats.contingency_tables import Table
from statsmodels.stats.multitest import multipletests

#: A run *solved* the task when at least this fraction of its final evaluation episodes
#: ended in success, and ended *trapped* when at least this fraction ended at the decoy.
MAJORITY = 0.5
OUTCOME_COLUMNS = [
    "env",
    "variant",
    "runs",
    "solved",
    "solved_frac",
    "fisher_p",
    "fisher_p_holm",
    "chi2_p",
    "trapped",
    "trapped_frac",
    "trapped_fisher_p",
    "trapped_fisher_p_holm",
    "trapped_chi2_p",
    "touch_rate",
    "cube_moved",
]


def solved(runs: pd.DataFrame) -> pd.Series:
    """Whether each run solved the task: final evaluation success >= :data:`MAJORITY`."""
    return runs.final_eval_success >= MAJORITY


def trapped(runs: pd.DataFrame) -> pd.Series:
    """Whether each run ended trapped at the decoy: final evaluation trapped rate >=
    :data:`MAJORITY`."""
    return runs.final_eval_trapped >= MAJORITY


def holm(p: pd.Series) -> pd.Series:
    """Holm's adjustment (statsmodels) of the p-values that are not NaN; NaN stays NaN."""
    out = pd.Series(np.nan, index=p.index)
    tested = p.notna()
    if tested.any():
        out[tested] = multipletests(p[tested].to_numpy(float), method="holm")[1]
    return out


def outcome_table(done: pd.DataFrame, reference: str = "original") -> pd.DataFrame:
    """Per env and variant: runs solved (final evaluation success >= 0.5) and, where the task
    has a decoy, trapped (final trapped rate >= 0.5), each with Fisher's exact test of the
    variant's proportion against ``reference``'s (two-sided, scipy; Holm-adjusted over the
    variants, statsmodels) and a chi-square test of independence over all variants
    (statsmodels' ``Table``; NaN where a column of the table is empty). On Push, the mean
    final evaluation touch rate and cube movement per variant."""
    rows = []
    for env, d in done.groupby("env", sort=True):
        marked = d.assign(_s=solved(d))
        has_decoy = "final_eval_trapped" in d and d.final_eval_trapped.notna().any()
        if has_decoy:
            marked = marked.assign(_t=trapped(d))
        counts = marked.groupby("variant", sort=True).agg(
            runs=("_s", "size"),
            solved=("_s", "sum"),
            **({"trapped": ("_t", "sum")} if has_decoy else {}),
        )
        chi2 = _chi2(counts[["solved"]].assign(unsolved=counts.runs - counts.solved))
        if has_decoy:
            trapped_chi2 = _chi2(counts[["trapped"]].assign(free=counts.runs - counts.trapped))
        push = {
            k: d.groupby("variant", sort=True)[f"final_eval_{k}"].mean()
            for k in ("touch_rate", "cube_moved")
            if f"final_eval_{k}" in d and d[f"final_eval_{k}"].notna().any()
        }
        ref = counts.loc[reference] if reference in counts.index else None
        env_rows = []
        for variant, c in counts.iterrows():
            row = {
                "env": env,
                "variant": variant,
                "runs": int(c.runs),
                "solved": int(c.solved),
                "solved_frac": c.solved / c.runs,
                "fisher_p": _fisher(c, ref, "solved", variant == reference),
                "chi2_p": chi2,
            }
            if has_decoy:
                row.update(
                    trapped=int(c.trapped),
                    trapped_frac=c.trapped / c.runs,
                    trapped_fisher_p=_fisher(c, ref, "trapped", variant == reference),
                    trapped_chi2_p=trapped_chi2,
                )
            row.update({k: means[variant] for k, means in push.items()})
            env_rows.append(row)
        _holm(env_rows, "fisher_p")
        if has_decoy:
            _holm(env_rows, "trapped_fisher_p")
        rows += env_rows
    return pd.DataFrame(rows).reindex(columns=OUTCOME_COLUMNS)


def _holm(rows: list[dict], key: str) -> None:
    # Holm's adjustment over the variants tested, as ``key + "_holm"``.
    adjusted = holm(pd.Series([r[key] for r in rows], dtype=float))
    for r, q in zip(rows, adjusted, strict=True):
        r[f"{key}_holm"] = q


def fisher_p(k: int, n: int, k_ref: int, n_ref: int) -> float:
    """Fisher's exact test (two-sided, scipy) of ``k`` of ``n`` runs against ``k_ref`` of
    ``n_ref``: the p-value of the 2 x 2 table [[k, n - k], [k_ref, n_ref - k_ref]]."""
    return float(sps.fisher_exact([[k, n - k], [k_ref, n_ref - k_ref]]).pvalue)


def _fisher(c, ref, column: str, is_reference: bool) -> float:
    if ref is None or is_reference:
        return math.nan
    return fisher_p(c[column], c.runs, ref[column], ref.runs)


def _chi2(table: pd.DataFrame) -> float:
    if len(table) < 2 or (table.sum(axis=0) == 0).any():
        return math.nan
    return float(Table(table.to_numpy(float)).test_nominal_association().pvalue)
