"""The Push plateau's outcomes (issue 22, part 1; ``docs/results/push_study/PLAN.md``):
touches and cube movement late in training, runs whose success beats chance, and the tests
the plan names, one observation per run."""

from __future__ import annotations

import math

import pandas as pd
from scipy import stats as sps

from torchrl_varcur.analysis.outcomes import _fisher, _holm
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


__all__ = ["CHANCE_ALPHA", "above_chance_table", "chance_of_success", "plateau_runs"]
