"""The Push plateau's outcomes (issue 22, part 1; ``docs/results/push_study/PLAN.md``):
touches and cube movement late in training, runs whose success beats chance, and the tests
the plan names, one observation per run."""

from __future__ import annotations

import math

import numpy as np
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
    draws: int = 100_000,
    seed: int = 0,
) -> float:
    """The success rate of a policy that never moves Push's cube: the fraction of episodes
    whose goal is drawn within ``threshold`` of the cube's start. Monte Carlo with the task's
    own draws, in its order (each episode: the goal's x, y, then the cube's, uniform in their
    squares) from ``RandomState(seed)``."""
    u = np.random.RandomState(seed).random_sample((draws, 4))
    goal = -goal_range / 2 + goal_range * u[:, :2]
    cube = -object_range / 2 + object_range * u[:, 2:]
    return float((np.linalg.norm(goal - cube, axis=1) < threshold).mean())


def plateau_runs(
    done: pd.DataFrame, curves: pd.DataFrame, chance: float, episodes: int, last: int = 100
) -> pd.DataFrame:
    """Per complete run: its final evaluation's successes out of ``episodes``, the one-sided
    exact binomial p of that many or more at the ``chance`` rate and whether it is below
    :data:`CHANCE_ALPHA` (``above_chance``), and the mean ``touch_rate`` and ``cube_moved``
    of its last ``last`` cycles (NaN where its curve has none)."""
    rows = []
    for run in done.itertuples():
        c = curves[curves.run_dir == run.run_dir]
        late = c[c.cycle > c.cycle.max() - last] if len(c) else c
        successes = (
            int(round(run.final_eval_success * episodes))
            if not math.isnan(run.final_eval_success)
            else None
        )
        p = math.nan if successes is None else float(sps.binom.sf(successes - 1, episodes, chance))
        rows.append(
            {
                "env": run.env,
                "variant": run.variant,
                "seed": run.seed,
                "run_dir": run.run_dir,
                "final_eval_success": run.final_eval_success,
                "successes": successes,
                "chance_p": p,
                "above_chance": bool(p < CHANCE_ALPHA),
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
    """Per env and variant: runs, runs above chance, and Fisher's exact test of that count
    against ``reference``'s (two-sided), Holm-adjusted over the variants."""
    rows = []
    for env, d in plateau.groupby("env", sort=True):
        counts = d.groupby("variant", sort=True).agg(
            runs=("above_chance", "size"), above=("above_chance", "sum")
        )
        ref = counts.loc[reference] if reference in counts.index else None
        env_rows = [
            {
                "env": env,
                "variant": variant,
                "runs": int(c.runs),
                "above_chance": int(c.above),
                "fisher_p": _fisher(c, ref, "above", variant == reference),
            }
            for variant, c in counts.iterrows()
        ]
        _holm(env_rows, "fisher_p")
        rows += env_rows
    columns = ["env", "variant", "runs", "above_chance", "fisher_p", "fisher_p_holm"]
    return pd.DataFrame(rows, columns=columns)


__all__ = ["CHANCE_ALPHA", "above_chance_table", "chance_of_success", "plateau_runs"]
