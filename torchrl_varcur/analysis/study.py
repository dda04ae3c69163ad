"""A pre-registered study's statistics (spec section 13): the coefficient each variant is
confirmed at, and the outcomes of runs that share seeds.

* :func:`select_coefficients`: per variant, the coefficient with the most solved screening
  runs; ties go to the smaller coefficient (the rule fixed in the study's ``PLAN.md``);
* :func:`solved` and :func:`trapped` (from :mod:`~torchrl_varcur.analysis.outcomes`): a run's
  primary and secondary outcome;
* :func:`paired_mcnemar`: every variant runs on the seeds ``original`` runs on (the same
  initial weights and goal draws), so each seed is a pair: the exact McNemar test on the
  seeds where the two disagree (statsmodels), Holm-adjusted over the variants, of either
  outcome;
* :func:`frames_to_solve` and :func:`survival`: frames to the first evaluation with success
  >= 0.5, censored at the budget where a run never gets there; Kaplan-Meier curves and the
  log-rank test against ``original`` (statsmodels' ``SurvfuncRight`` and ``survdiff``),
  Holm-adjusted;
* :func:`signal_places`: where the signal points, its mean at the decoy, at the goal and
  elsewhere over training; :func:`signal_scale` (exploratory): how large it stayed after
  ``bonus_norm``, at the first cycle and over the second half;
* :func:`solved_differences` (exploratory, added after the decoy study's plan): how far the
  tests reach, the difference in solved fraction from ``original`` with its unadjusted
  interval, and the fewest solved runs Fisher's test could tell from ``original``'s count.

Fisher's exact test of solved counts (in :mod:`~torchrl_varcur.analysis.outcomes`), the IQM
and the probability of improvement (:mod:`~torchrl_varcur.analysis.robust`) are the sweep
analysis' own.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from statsmodels.duration.survfunc import SurvfuncRight, survdiff
from statsmodels.stats.contingency_tables import mcnemar
from statsmodels.stats.proportion import confint_proportions_2indep, proportion_confint

from torchrl_varcur.analysis.outcomes import MAJORITY, fisher_p, holm, solved
from torchrl_varcur.analysis.stats import ALPHA

REFERENCE = "original"
DIFFERENCE_COLUMNS = [
    "env",
    "variant",
    "runs",
    "solved",
    "reference_runs",
    "reference_solved",
    "variants",
    "difference",
    "diff_ci_low",
    "diff_ci_high",
    "detectable_first",
    "detectable_last",
]
#: The variant whose grid is over c2 (the entropy bonus); every other over c3 (RND: c_int).
ENTROPY_VARIANT = "original_entropy"


def strength(runs: pd.DataFrame) -> pd.Series:
    """The coefficient a variant's grid varies, per run: c2 (``entropy_coeff``) for
    ``original_entropy``, else c3 (``variance_coeff``; RND's ``c_int``); NaN for ``original``."""
    c = runs.variance_coeff.where(runs.variant_name != ENTROPY_VARIANT, runs.entropy_coeff)
    return c.where(runs.variant_name != REFERENCE)


def select_coefficients(screening: pd.DataFrame) -> pd.DataFrame:
    """Per variant (``variant_name``) and coefficient: runs and runs solved in screening, and
    ``selected`` on the coefficient with the most solved runs (ties: the smaller)."""
    done = screening[screening.status == "complete"].assign(
        coefficient=lambda d: strength(d), solved=lambda d: solved(d)
    )
    table = (
        done.groupby(["env", "variant_name", "coefficient"], dropna=False, sort=True)
        .agg(runs=("solved", "size"), solved=("solved", "sum"))
        .reset_index()
    )
    table["selected"] = False
    for _, d in table.groupby(["env", "variant_name"], sort=False):
        # Most solved first, then the smaller coefficient (NaN, original's, sorts last).
        best = d.sort_values(["solved", "coefficient"], ascending=[False, True]).index[0]
        table.loc[best, "selected"] = True
    table["solved"] = table.solved.astype(int)
    return table


def paired_mcnemar(done: pd.DataFrame, reference: str = REFERENCE, outcome=solved) -> pd.DataFrame:
    """Per env and variant: the seeds both it and ``reference`` ran, split by which of the two
    had the ``outcome`` (a function of runs: :func:`solved`, the default, or :func:`trapped`;
    ``both``, ``variant_only``, ``reference_only``, ``neither``), the exact McNemar p
    (binomial on the discordant seeds) and its Holm adjustment over the variants."""
    rows = []
    for env, d in done.groupby("env", sort=True):
        ref = d[d.variant == reference].set_index("seed")
        ref_had = outcome(ref)
        for variant, v in d[d.variant != reference].groupby("variant", sort=True):
            pairs = pd.concat(
                [outcome(v.set_index("seed")).rename("v"), ref_had.rename("r")],
                axis=1,
                join="inner",
            )
            v_, r_ = pairs.v.astype(bool), pairs.r.astype(bool)
            table = [[int((v_ & r_).sum()), int((v_ & ~r_).sum())]]
            table.append([int((~v_ & r_).sum()), int((~v_ & ~r_).sum())])
            discordant = table[0][1] + table[1][0]
            p = float(mcnemar(table, exact=True).pvalue) if discordant else 1.0
            rows.append(
                {
                    "env": env,
                    "variant": variant,
                    "pairs": len(pairs),
                    "both": table[0][0],
                    "variant_only": table[0][1],
                    "reference_only": table[1][0],
                    "neither": table[1][1],
                    "mcnemar_p": p if len(pairs) else math.nan,
                }
            )
    out = pd.DataFrame(rows)
    if len(out):
        out["mcnemar_p_holm"] = out.groupby("env", group_keys=False).mcnemar_p.apply(holm)
    return out


def frames_to_solve(curves: pd.DataFrame, done: pd.DataFrame, budget_frames: int) -> pd.DataFrame:
    """Per complete run: the frames at its first evaluation with success >= 0.5 (``event``
    true), or ``budget_frames`` and ``event`` false where it never got there (censored)."""
    evals = curves[curves.run_dir.isin(set(done.run_dir)) & curves.eval_success.notna()]
    first = evals[evals.eval_success >= MAJORITY].groupby("run_dir").frames.min()
    out = done[["run_dir", "env", "variant", "seed"]].copy()
    out["frames"] = out.run_dir.map(first)
    out["event"] = out.frames.notna()
    out["frames"] = out.frames.fillna(budget_frames).astype(float)
    return out.reset_index(drop=True)


def survival(
    fts: pd.DataFrame, reference: str = REFERENCE, budget_frames: float | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(curves, tests)`` from :func:`frames_to_solve`: each variant's Kaplan-Meier estimate
    of the fraction of runs not yet solved after ``frames`` (from ``1`` at 0 to
    ``budget_frames``, default the last run's frames, where runs are censored), and the
    log-rank test of each variant against ``reference`` in its env (chi-square with 1 df,
    its p and Holm's adjustment over the variants)."""
    curves, tests = [], []
    for env, d in fts.groupby("env", sort=True):
        for variant, v in d.groupby("variant", sort=True):
            fit = SurvfuncRight(v.frames.to_numpy(float), v.event.to_numpy(int))
            # from 1 at 0 to the budget (the largest frames: censored runs end there), the
            # estimate rounded to 12 places (its last bits depend on the CPU's float kernels)
            last = fit.surv_prob[-1] if len(fit.surv_prob) else 1.0
            end = v.frames.max() if budget_frames is None else max(budget_frames, v.frames.max())
            times = np.concatenate([[0.0], fit.surv_times, [end]])
            probs = np.round(np.concatenate([[1.0], fit.surv_prob, [last]]), 12)
            if times[-2] == times[-1]:  # the last event at the budget: no flat end to add
                times, probs = times[:-1], probs[:-1]
            curves += [
                {"env": env, "variant": variant, "frames": t, "unsolved": p}
                for t, p in zip(times, probs, strict=True)
            ]
        ref = d[d.variant == reference]
        for variant, v in d[d.variant != reference].groupby("variant", sort=True):
            both = pd.concat([v, ref])
            if not len(ref) or not both.event.any():
                stat, p = math.nan, math.nan
            else:
                stat, p = survdiff(
                    both.frames.to_numpy(float),
                    both.event.to_numpy(int),
                    (both.variant == reference).to_numpy(int),
                )
            tests.append(
                {
                    "env": env,
                    "variant": variant,
                    "runs": len(v),
                    "reached": int(v.event.sum()),  # runs with an evaluation >= 0.5
                    "logrank_chi2": float(stat),
                    "logrank_p": float(p),
                }
            )
    tests = pd.DataFrame(tests)
    if len(tests):
        tests["logrank_p_holm"] = tests.groupby("env", group_keys=False).logrank_p.apply(holm)
    return pd.DataFrame(curves), tests


#: Where the signal is measured (per cycle, ``metrics.csv``): the loss' mean over the
#: rollout, and the steps' means at the decoy, at the goal and elsewhere.
PLACES = {
    "signal_mean": "variance_bonus_mean",
    "at_decoy": "variance_bonus_decoy",
    "at_goal": "variance_bonus_goal",
    "elsewhere": "variance_bonus_elsewhere",
}


def signal_places(curves: pd.DataFrame, done: pd.DataFrame) -> pd.DataFrame:
    """Per env and variant with a signal: the mean over its runs of each run's mean over
    training of :data:`PLACES`, and ``decoy_over_elsewhere`` and ``goal_over_elsewhere``,
    their ratios (> 1: the signal is larger at the decoy, or the goal, than elsewhere)."""
    columns = ["env", "variant", "runs", *PLACES, "decoy_over_elsewhere", "goal_over_elsewhere"]
    present = {k: v for k, v in PLACES.items() if v in curves}
    if "signal_mean" not in present:
        return pd.DataFrame(columns=columns)
    c = curves[curves.run_dir.isin(set(done.run_dir))]
    per_run = c.groupby(["env", "variant", "run_dir"])[list(present.values())].mean()
    per_run = per_run.rename(columns={v: k for k, v in present.items()})
    table = per_run.groupby(["env", "variant"]).mean()
    table["runs"] = per_run.groupby(["env", "variant"]).size()
    table = table[table.signal_mean.notna()].reset_index()
    if "at_decoy" in table and "elsewhere" in table:
        table["decoy_over_elsewhere"] = table.at_decoy / table.elsewhere
    if "at_goal" in table and "elsewhere" in table:
        table["goal_over_elsewhere"] = table.at_goal / table.elsewhere
    return table.reindex(columns=columns)


#: The signal's scale per cycle (``metrics.csv``): its std after ``bonus_norm`` over the
#: rollout, and the mean term that enters the advantage (c3 x the signal or its division).
SCALES = {"std": "variance_bonus_std", "term": "variance_term_mean"}


def signal_scale(curves: pd.DataFrame, done: pd.DataFrame) -> pd.DataFrame:
    """Per env and variant with a signal: the mean over its runs of :data:`SCALES` at the first
    cycle (``*_first``) and of each run's mean over the second half of its cycles
    (``*_second_half``). ``bonus_norm=running_std`` divides by the std of everything seen so
    far: where the raw signal shrinks after the first rollouts, ``std_second_half`` falls
    well below 1 and the signal's strength with it."""
    columns = ["env", "variant", "runs"] + [
        f"{k}_{w}" for k in SCALES for w in ("first", "second_half")
    ]
    if not set(SCALES.values()) <= set(curves):
        return pd.DataFrame(columns=columns)
    c = curves[curves.run_dir.isin(set(done.run_dir))]
    c = c[c[SCALES["std"]].notna()]
    if not len(c):
        return pd.DataFrame(columns=columns)
    first = c.cycle == c.groupby("run_dir").cycle.transform("min")
    half = c.cycle >= c.groupby("run_dir").cycle.transform(lambda x: (x.min() + x.max() + 1) / 2)
    keys, short = ["env", "variant", "run_dir"], {v: k for k, v in SCALES.items()}
    per_run = pd.concat(
        [
            c[rows].groupby(keys)[list(short)].mean().rename(columns=short).add_suffix(f"_{when}")
            for rows, when in ((first, "first"), (half, "second_half"))
        ],
        axis=1,
    )
    table = per_run.groupby(["env", "variant"]).mean()
    table["runs"] = per_run.groupby(["env", "variant"]).size()
    return table.reset_index().reindex(columns=columns)


def solved_fractions(done: pd.DataFrame, stage: str, alpha: float = 0.05) -> pd.DataFrame:
    """Per env and variant: runs, runs solved, the fraction and its Wilson ``1 - alpha``
    interval (statsmodels), labelled with ``stage``."""
    rows = []
    for (env, variant), d in done.groupby(["env", "variant"], sort=True):
        n, k = len(d), int(solved(d).sum())
        low, high = proportion_confint(k, n, alpha=alpha, method="wilson")
        rows.append(
            {
                "stage": stage,
                "env": env,
                "variant": variant,
                "variant_name": d.variant_name.iloc[0],
                "runs": n,
                "solved": k,
                "fraction": k / n,
                "ci_low": float(low),
                "ci_high": float(high),
            }
        )
    return pd.DataFrame(rows)


def _detectable(n: int, k_ref: int, n_ref: int, threshold: float) -> float:
    """The fewest solved runs of ``n`` above ``k_ref / n_ref`` whose Fisher p (the outcome
    table's own test) against ``k_ref`` of ``n_ref`` is below ``threshold``; NaN if none."""
    for x in range(n + 1):
        if x * n_ref <= k_ref * n:
            continue
        if fisher_p(x, n, k_ref, n_ref) < threshold:
            return float(x)
    return math.nan


def solved_differences(
    done: pd.DataFrame, reference: str = REFERENCE, alpha: float = ALPHA
) -> pd.DataFrame:
    """How far the solved-count tests reach, per env and variant against ``reference``
    (exploratory): the difference in solved fraction with Newcombe's hybrid score
    ``1 - alpha`` interval, unadjusted for the other variants (statsmodels'
    ``confint_proportions_2indep``, ``method="newcomb"``), and the fewest solved runs (of the
    variant's) that Fisher's exact test against ``reference``'s count would reject below
    ``alpha / m`` (``detectable_first``: Holm's first step, m variants; no variant is
    rejected unless one gets there) and below ``alpha`` (``detectable_last``: Holm's last
    step, reached only once every other variant is rejected); NaN where no count would."""
    rows = []
    for env, d in done.groupby("env", sort=True):
        ref = d[d.variant == reference]
        others = d[d.variant != reference]
        if not len(ref) or not len(others):
            continue
        k_ref, n_ref = int(solved(ref).sum()), len(ref)
        m = others.variant.nunique()
        for variant, v in others.groupby("variant", sort=True):
            k, n = int(solved(v).sum()), len(v)
            low, high = confint_proportions_2indep(
                k, n, k_ref, n_ref, method="newcomb", compare="diff", alpha=alpha
            )
            rows.append(
                {
                    "env": env,
                    "variant": variant,
                    "runs": n,
                    "solved": k,
                    "reference_runs": n_ref,
                    "reference_solved": k_ref,
                    "variants": m,
                    "difference": k / n - k_ref / n_ref,
                    "diff_ci_low": float(low),
                    "diff_ci_high": float(high),
                    "detectable_first": _detectable(n, k_ref, n_ref, alpha / m),
                    "detectable_last": _detectable(n, k_ref, n_ref, alpha),
                }
            )
    return pd.DataFrame(rows, columns=DIFFERENCE_COLUMNS)


def outcome_classes(curves: pd.DataFrame, cycles) -> pd.DataFrame:
    """Per run (``run_dir``) and length: its class at the evaluation after ``cycles`` cycles,
    ``solved`` (success >= 0.5), ``trapped`` (trapped rate >= 0.5) or ``neither``; a run
    without an evaluation there is left out."""
    rows = []
    for run, d in curves[curves.eval_success.notna()].groupby("run_dir", sort=True):
        at = d.set_index(d.cycle.astype(int) + 1)
        for c in cycles:
            if c not in at.index:
                continue
            row = at.loc[c]
            cls = (
                "solved"
                if row.eval_success >= MAJORITY
                else "trapped"
                if row.get("eval_trapped", math.nan) >= MAJORITY
                else "neither"
            )
            rows.append({"run_dir": run, "seed": row.get("seed"), "cycles": c, "class": cls})
    return pd.DataFrame(rows)


def stable_budget(classes: pd.DataFrame, max_changes: int = 1) -> pd.DataFrame:
    """For each length ``B`` whose ``2B`` was measured: how many runs changed class between
    them, how many moved from trapped to solved, the trapped fractions, and ``stable`` where
    at most ``max_changes`` runs changed class (so at most that many escaped the trap: spec
    section 13, a budget at which ``original``'s outcome has stopped changing). The budget
    is the smallest stable ``B``."""
    wide = classes.pivot(index="run_dir", columns="cycles", values="class")
    rows = []
    for b in sorted(wide.columns):
        if 2 * b not in wide.columns:
            continue
        now, later = wide[b], wide[2 * b]
        both = now.notna() & later.notna()
        now, later = now[both], later[both]
        rows.append(
            {
                "budget": b,
                "runs": int(both.sum()),
                "solved": int((now == "solved").sum()),
                "trapped": int((now == "trapped").sum()),
                "neither": int((now == "neither").sum()),
                "trapped_at_2B": int((later == "trapped").sum()),
                "changed_class": int((now != later).sum()),
                "trapped_to_solved": int(((now == "trapped") & (later == "solved")).sum()),
                "stable": bool((now != later).sum() <= max_changes),
            }
        )
    return pd.DataFrame(rows)
