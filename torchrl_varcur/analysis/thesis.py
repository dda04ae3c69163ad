"""The thesis' Table 1 beside ours (issue 22, part 2).

* :data:`THESIS_TABLE1`: the thesis' numbers, as printed;
* :func:`three_way_table1`: per env and model, the thesis' difference from ``original`` in
  ``best_iteration`` and its verdict, ours on the same question with one observation per run
  (Tukey HSD), and the thesis' method on our runs (every cycle an observation);
* :func:`same_seed_control`: where models share seeds, whether each model's runs behaved
  exactly as ``original``'s on the same seed (in the as-run form they must: the variance
  term never reaches the gradient).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

#: The thesis' Table 1 (section 4.2): each variance model's mean difference from ``original``
#: (without entropy) in the convergence cycle (``best_iteration``) over 500 cycles, 20 runs
#: per model, and whether the thesis calls it significant ("*" marks the insignificant
#: ones). Its mean cycle was 474.0 on PandaReachDense and 230.9 on PandaPushDense.
THESIS_TABLE1 = pd.DataFrame(
    [
        ("PandaReachDense", "absolute", -3.5, False),
        ("PandaReachDense", "noise", 2.1, False),
        ("PandaReachDense", "tvad", -9.3, True),
        ("PandaReachDense", "tv", -2.6, False),
        ("PandaReachDense", "evad", -8.3, True),
        ("PandaReachDense", "ev", -1.7, False),
        ("PandaPushDense", "absolute", -89.6, True),
        ("PandaPushDense", "noise", -29.0, True),
        ("PandaPushDense", "tvad", -35.9, True),
        ("PandaPushDense", "tv", -70.5, True),
        ("PandaPushDense", "evad", -131.3, True),
        ("PandaPushDense", "ev", -98.5, True),
    ],
    columns=["env", "variant", "meandiff", "significant"],
)

THREE_WAY_COLUMNS = [
    "env",
    "variant",
    "thesis_meandiff",
    "thesis_significant",
    "per_run_meandiff",
    "per_run_p_adj",
    "per_run_significant",
    "pseudo_meandiff",
    "pseudo_p_adj",
    "pseudo_significant",
]


def three_way_table1(per_run: pd.DataFrame, pseudo: pd.DataFrame) -> pd.DataFrame:
    """The thesis' Table 1, ours with one observation per run (``per_run``: the analysis'
    ``table1``, Tukey HSD on ``best_iteration``) and the thesis' method on our runs
    (``pseudo``: ``table1_pseudo``, every cycle an observation), one row per env and model
    that any of the three has, for the envs ours has (a side that lacks a row is NaN)."""

    def side(table: pd.DataFrame, prefix: str) -> pd.DataFrame:
        cols = ["env", "variant", "meandiff", "p_adj", "significant"]
        if not len(table):
            return pd.DataFrame(columns=["env", "variant"] + [f"{prefix}_{c}" for c in cols[2:]])
        t = table[[c for c in cols if c in table.columns]]
        return t.rename(columns={c: f"{prefix}_{c}" for c in cols[2:]})

    envs = set(per_run.get("env", [])) | set(pseudo.get("env", []))
    thesis = THESIS_TABLE1[THESIS_TABLE1.env.isin(envs)].rename(
        columns={"meandiff": "thesis_meandiff", "significant": "thesis_significant"}
    )
    out = thesis.merge(side(per_run, "per_run"), on=["env", "variant"], how="outer")
    out = out.merge(side(pseudo, "pseudo"), on=["env", "variant"], how="outer")
    return out.reindex(columns=THREE_WAY_COLUMNS).reset_index(drop=True)


#: What a run did (not what it computed on the side, like its variance signal).
BEHAVIOUR = ("cycle_reward", "eval_return", "eval_success")


def same_seed_control(
    curves: pd.DataFrame, done: pd.DataFrame, reference: str = "original"
) -> pd.DataFrame:
    """Per env, model and seed that ``reference`` also ran: the largest absolute difference
    from ``reference``'s run on that seed over every cycle of :data:`BEHAVIOUR` (NaN where
    both are NaN counts as equal) and of ``best_iteration`` and ``best_reward``, and whether
    all of them are exactly 0 (``identical``). Cycles that one run lacks make it differ."""
    keep = curves[curves.run_dir.isin(set(done.run_dir))]
    rows = []
    for env, d in keep.groupby("env", sort=True):
        runs = done[done.env == env].set_index(["variant", "seed"])
        ref = {s: c.set_index("cycle") for s, c in d[d.variant == reference].groupby("seed")}
        for (variant, seed), c in d[d.variant != reference].groupby(["variant", "seed"]):
            if seed not in ref:
                continue
            ours, theirs = c.set_index("cycle"), ref[seed]
            worst = 0.0 if ours.index.equals(theirs.index) else np.inf
            for col in BEHAVIOUR:
                if col in ours and col in theirs and worst < np.inf:
                    a = ours[col].to_numpy(float)
                    b = theirs[col].to_numpy(float)
                    both_nan = np.isnan(a) & np.isnan(b)
                    diff = np.where(both_nan, 0.0, np.abs(a - b))
                    worst = max(worst, float(np.nan_to_num(diff, nan=np.inf).max(initial=0)))
            summary = [
                abs(float(runs.loc[(variant, seed), k]) - float(runs.loc[(reference, seed), k]))
                for k in ("best_iteration", "best_reward")
            ]
            rows.append(
                {
                    "env": env,
                    "variant": variant,
                    "seed": seed,
                    "max_abs_diff": worst,
                    "best_iteration_diff": summary[0],
                    "best_reward_diff": summary[1],
                    "identical": worst == 0.0 and summary == [0.0, 0.0],
                }
            )
    columns = ["env", "variant", "seed", "max_abs_diff", "best_iteration_diff"]
    return pd.DataFrame(rows, columns=[*columns, "best_reward_diff", "identical"])


__all__ = ["BEHAVIOUR", "THESIS_TABLE1", "same_seed_control", "three_way_table1"]
