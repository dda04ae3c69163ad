"""The Push plateau's outcomes (issue 22, part 1; ``docs/results/push_study/PLAN.md``):
touches and cube movement late in training, runs whose success beats chance, and the tests
the plan names, one observation per run."""

from __future__ import annotations

import math

import pandas as pd
from scipy import stats as sps

from torchrl_varcur.analysis.outcomes import _fisher, _holm
from torchrl_varcur.analysis.stats import ALPHA
from torchrl_varcur.envs.constants import DISTANCE_THRESHOLD, GOAL_RANGE, OBJECT_RANGE

#: The one-sided level at which a run's evaluation successes beat chance.
CHANCE_ALPHA = 0.05
PLATEAU_COLUMNS = [
    "env",
    "variant",
    "seed",
    "run_dir",
    "final_eval_success",
    "final_eval_touch_rate",
    "successes",
    "chance_p",
    "above_chance",
    "touch_rate_last",
    "cube_moved_last",
]


def chance_of_success(
    goal_range: float = GOAL_RANGE,
    object_range: float = OBJECT_RANGE,
    threshold: float = DISTANCE_THRESHOLD,
) -> float:
    """The success rate of a policy that never moves Push's cube: the probability that the
    goal, uniform in a square of side ``goal_range``, is drawn within ``threshold`` of the
    cube's start, uniform in a square of side ``object_range``, independently (the task's
    draws). For equal squares of side L and r <= L, the closed form of the difference's
    triangular density integrated over the disc: (pi r^2 L^2 - 8 L r^3 / 3 + r^4 / 2) / L^4
    (0.0753 at panda-gym's 0.3 m and 0.05 m)."""
    if goal_range != object_range or threshold > goal_range:
        raise ValueError("the closed form needs equal squares and threshold <= their side")
    side, r = goal_range, threshold
    return (math.pi * r**2 * side**2 - 8 * side * r**3 / 3 + r**4 / 2) / side**4


def plateau_runs(
    done: pd.DataFrame, curves: pd.DataFrame, chance: float, episodes: int, last: int = 100
) -> pd.DataFrame:
    """Per complete run: its final evaluation's successes out of ``episodes``, the one-sided
    exact binomial p of that many or more at the ``chance`` rate and whether it is below
    :data:`CHANCE_ALPHA` (``above_chance``; None without a final evaluation), and the mean
    ``touch_rate`` and ``cube_moved`` of its last ``last`` cycles (NaN for a run of fewer
    cycles: the window is the plan's, not whatever a short run has)."""
    rows = []
    for run in done.itertuples():
        c = curves[curves.run_dir == run.run_dir]
        long_enough = len(c) and c.cycle.nunique() >= last
        late = c[c.cycle > c.cycle.max() - last] if long_enough else c.iloc[:0]
        evaluated = not math.isnan(run.final_eval_success)
        successes = int(round(run.final_eval_success * episodes)) if evaluated else None
        p = float(sps.binom.sf(successes - 1, episodes, chance)) if evaluated else math.nan
        rows.append(
            {
                "env": run.env,
                "variant": run.variant,
                "seed": run.seed,
                "run_dir": run.run_dir,
                "final_eval_success": run.final_eval_success,
                "final_eval_touch_rate": getattr(run, "final_eval_touch_rate", math.nan),
                "successes": successes,
                "chance_p": p,
                "above_chance": bool(p < CHANCE_ALPHA) if evaluated else None,
                "touch_rate_last": _late_mean(late, "touch_rate"),
                "cube_moved_last": _late_mean(late, "cube_moved"),
            }
        )
    return pd.DataFrame(rows, columns=PLATEAU_COLUMNS)


def _late_mean(late: pd.DataFrame, column: str) -> float:
    if column not in late or not late[column].notna().any():
        return math.nan
    return float(late[column].mean())


def above_chance_table(plateau: pd.DataFrame, reference: str = "original") -> pd.DataFrame:
    """Per env and variant: the runs with a final evaluation, those above chance, Fisher's
    exact test of that count against ``reference``'s (two-sided: the direction is read from
    the counts), Holm-adjusted over the variants; and the variant's mean last-cycles touch
    rate and cube movement."""
    rows = []
    for env, d in plateau.groupby("env", sort=True):
        rated = d[d.above_chance.notna()].assign(above=lambda x: x.above_chance.astype(bool))
        counts = rated.groupby("variant", sort=True).agg(
            runs=("above", "size"), above=("above", "sum")
        )
        late = d.groupby("variant", sort=True)[["touch_rate_last", "cube_moved_last"]].mean()
        ref = counts.loc[reference] if reference in counts.index else None
        env_rows = [
            {
                "env": env,
                "variant": variant,
                "runs": int(c.runs),
                "above_chance": int(c.above),
                "fisher_p": _fisher(c, ref, "above", variant == reference),
                "touch_rate_last": late.loc[variant, "touch_rate_last"],
                "cube_moved_last": late.loc[variant, "cube_moved_last"],
            }
            for variant, c in counts.iterrows()
        ]
        _holm(env_rows, "fisher_p")
        rows += env_rows
    columns = ["env", "variant", "runs", "above_chance", "fisher_p", "fisher_p_holm"]
    return pd.DataFrame(rows, columns=[*columns, "touch_rate_last", "cube_moved_last"])


#: The plan's two predictions: the variants each one is about.
P1_VARIANTS = ("tvad", "evad", "tdv", "tdvad")
P2_VARIANTS = ("rnd", "original_entropy")
#: The primary touch outcome (the last 100 cycles' mean touch rate).
PRIMARY = "touch_rate_last"
HYPOTHESIS_COLUMNS = [
    "prediction",
    "variant",
    "label",
    "touch_vs_original",
    "touch_vs_original_p",
    "above_vs_original",
    "above_p_holm",
    "helps",
    "touch_vs_noise",
    "touch_vs_noise_p",
    "beats_noise",
]


def plateau_hypotheses(
    games_howell: pd.DataFrame,
    above_chance: pd.DataFrame,
    names: dict[str, str],
    alpha: float = ALPHA,
    env: str = "PandaPushDense",
) -> pd.DataFrame:
    """The plateau plan's decision rule (``docs/results/push_study/PLAN.md``), per variant of
    P1 (``tvad``, ``evad``, ``tdv``, ``tdvad``) and P2 (``rnd``, ``original_entropy``), from an
    analysis' ``plateau_games_howell`` and ``above_chance`` tables: ``helps`` = a higher late
    touch rate than ``original`` (Games-Howell ``p_adj < alpha`` with a positive difference)
    or more runs above chance (Holm-adjusted Fisher ``p < alpha`` with a larger count);
    for P2 also ``beats_noise`` = a higher late touch rate than ``noise`` (Games-Howell).
    Differences are the variant's mean (count) minus the other's; an undefined test (NaN p)
    rejects nothing. P1 holds where no P1 row ``helps``; P2 holds for each P2 row that
    ``helps`` and ``beats_noise``.

    ``names`` maps the analysis' variant labels to variant names (its ``runs`` table's
    ``variant`` and ``variant_name``). Raises ``ValueError`` before any decision where a
    variant the rule needs is missing or has more than one label (one coefficient per
    variant in this study), or a table lacks ``env`` or its pair."""
    labels: dict[str, list[str]] = {}
    for label, name in names.items():
        labels.setdefault(name, []).append(label)
    needed = ("original", "noise", *P1_VARIANTS, *P2_VARIANTS)
    missing = [v for v in needed if v not in labels]
    if missing:
        raise ValueError(f"the analysis has no runs of {missing}")
    twice = {v: sorted(labels[v]) for v in needed if len(labels[v]) > 1}
    if twice:
        raise ValueError(f"one label per variant expected, got {twice}")
    label = {v: labels[v][0] for v in needed}
    pairs = games_howell[(games_howell.env == env) & (games_howell.metric == PRIMARY)]
    counts = above_chance[above_chance.env == env].set_index("variant")

    def touch(variant: str, other: str) -> tuple[float, float]:
        a, b = label[variant], label[other]
        row = pairs[(pairs.group1 == b) & (pairs.group2 == a)]
        sign = 1.0
        if not len(row):
            row, sign = pairs[(pairs.group1 == a) & (pairs.group2 == b)], -1.0
        if len(row) != 1:
            raise ValueError(f"no Games-Howell pair {a} - {b} on {PRIMARY} for {env}")
        return sign * float(row.meandiff.iloc[0]), float(row.p_adj.iloc[0])

    for v in ("original", *P1_VARIANTS, *P2_VARIANTS):
        if label[v] not in counts.index:
            raise ValueError(f"the above-chance table has no row for {label[v]} in {env}")
    rows = []
    for prediction, variants in (("P1", P1_VARIANTS), ("P2", P2_VARIANTS)):
        for v in variants:
            diff, p = touch(v, "original")
            above = int(counts.loc[label[v], "above_chance"])
            above -= int(counts.loc[label["original"], "above_chance"])
            p_holm = float(counts.loc[label[v], "fisher_p_holm"])
            row = {
                "prediction": prediction,
                "variant": v,
                "label": label[v],
                "touch_vs_original": diff,
                "touch_vs_original_p": p,
                "above_vs_original": above,
                "above_p_holm": p_holm,
                "helps": bool((p < alpha and diff > 0) or (p_holm < alpha and above > 0)),
            }
            if prediction == "P2":
                diff, p = touch(v, "noise")
                row.update(touch_vs_noise=diff, touch_vs_noise_p=p)
                row["beats_noise"] = bool(p < alpha and diff > 0)
            rows.append(row)
    return pd.DataFrame(rows, columns=HYPOTHESIS_COLUMNS)


__all__ = [
    "CHANCE_ALPHA",
    "P1_VARIANTS",
    "P2_VARIANTS",
    "above_chance_table",
    "chance_of_success",
    "plateau_hypotheses",
    "plateau_runs",
]
