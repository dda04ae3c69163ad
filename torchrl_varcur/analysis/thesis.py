"""The thesis' Table 1 beside ours (issue 22, part 2).

* :data:`THESIS_TABLE1`: the thesis' numbers, as printed;
* :func:`thesis_pseudo_replicated`: the thesis' method on our runs, each run's
  ``best_iteration`` and ``best_reward`` counted once per cycle (its df);
* :func:`three_way_table1`: per env and model, the thesis' difference from ``original`` in
  ``best_iteration`` and its verdict, ours on the same question with one observation per run
  (Tukey HSD), and the thesis' method on our runs;
* :func:`table1_hypotheses`: the study plan's decision rule (H1, H2) over both analyses'
  ANOVAs;
* :func:`same_seed_control`: where models share seeds, whether each model's runs behaved
  exactly as ``original``'s on the same seed (in the as-run form they must: the variance
  term never reaches the gradient).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from torchrl_varcur.analysis.outcomes import holm
from torchrl_varcur.analysis.stats import ALPHA, pseudo_replicated

#: The thesis' Table 1 (section 4.2): each variance model's mean difference from ``original``
#: (without entropy) in the convergence cycle (``best_iteration``) over 500 cycles (20 runs
#: per model as it states; its code ran 10, spec section 9), and whether the thesis calls it
#: significant ("*" marks the insignificant ones). Its mean cycle was 474.0 on
#: PandaReachDense and 230.9 on PandaPushDense.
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

#: The columns of :func:`three_way_table1`: the thesis', ours per run, the thesis' method on ours.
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


def thesis_pseudo_replicated(
    curves: pd.DataFrame, done: pd.DataFrame, reference: str = "original"
) -> dict[str, pd.DataFrame]:
    """The thesis' ANOVA, Tukey HSD and Table 1 on our runs, done its way: each complete
    run's ``best_iteration`` and ``best_reward`` counted once per cycle of its curve (so the
    residual df is runs x cycles - groups, the thesis' 9,592), through
    :func:`~torchrl_varcur.analysis.stats.pseudo_replicated`; the tables of both metrics
    stacked (``metric`` says which). Wrong by design: shown only to reproduce the thesis."""
    per_run = done[["run_dir", "best_iteration", "best_reward"]]
    cycles = curves[curves.run_dir.isin(set(done.run_dir))][["run_dir", "env", "variant", "cycle"]]
    copies = cycles.merge(per_run, on="run_dir", how="inner")
    out: dict[str, list] = {}
    for metric in ("best_iteration", "best_reward"):
        for name, table in pseudo_replicated(copies, done, metric, reference).items():
            out.setdefault(name, []).append(table)
    return {name: pd.concat(tables, ignore_index=True) for name, tables in out.items()}


def three_way_table1(per_run: pd.DataFrame, pseudo: pd.DataFrame) -> pd.DataFrame:
    """The thesis' Table 1, ours with one observation per run (``per_run``: the analysis'
    ``table1``, Tukey HSD on ``best_iteration``) and the thesis' method on our runs
    (``pseudo``: :func:`thesis_pseudo_replicated`'s ``table1_pseudo``, its ``best_iteration``
    rows), one row per env and model that any of the three has, for the envs ours has (a side
    that lacks a row is NaN). Envs and models match by label: an env split by a
    number-changing key (``PandaReachDense[ppo.lr=...]``) gets no thesis rows."""
    if "metric" in pseudo.columns:
        pseudo = pseudo[pseudo.metric == "best_iteration"]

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


#: The metrics and envs of Table 1's hypotheses (``docs/results/thesis_table1/PLAN.md``, H1
#: and H2): the four ANOVAs of each family.
HYPOTHESIS_METRICS = ("best_iteration", "best_reward")
HYPOTHESIS_ENVS = ("PandaPushDense", "PandaReachDense")
_ANOVA_COLUMNS = ["env", "metric", "F", "p", "df_between", "df_within"]


def table1_hypotheses(
    per_run: pd.DataFrame,
    pseudo: pd.DataFrame,
    alpha: float = ALPHA,
    envs: tuple[str, ...] | None = HYPOTHESIS_ENVS,
) -> pd.DataFrame:
    """The Table 1 plan's decision rule: per env and metric (``best_iteration``,
    ``best_reward``), the one-way ANOVA with one observation per run (``per_run``: the
    analyses' ``anova`` tables, concatenated over envs) and the thesis' method
    (``pseudo``: their ``anova_pseudo`` tables). Each family, the plan's four ANOVAs
    (2 envs x 2 metrics), is Holm-adjusted over all four
    (:func:`~torchrl_varcur.analysis.outcomes.holm`), an undefined ANOVA (p NaN: no
    variance between or within models) counted as p = 1, so that it rejects nothing and the
    family keeps its size; ``*_rejects`` is ``p_holm < alpha``. H1 holds where no
    ``per_run_rejects``; ``artefact`` marks where H2 holds: the thesis' method rejects, one
    observation per run does not (the same Holm on both sides, which works against H2).

    Raises ``ValueError`` before any test where a side lacks a column, an env of ``envs``
    (None: whichever envs the tables hold) or a metric, holds one twice, or where the two
    sides' ANOVAs compare different numbers of models (tables of different analyses)."""
    sides = {}
    for name, table in (("per_run", per_run), ("pseudo", pseudo)):
        missing = [c for c in _ANOVA_COLUMNS if c not in table.columns]
        if missing:
            raise ValueError(f"the {name} ANOVAs lack the column(s) {missing}")
        t = table.loc[table.metric.isin(HYPOTHESIS_METRICS), _ANOVA_COLUMNS]
        twice = t[t.duplicated(["env", "metric"])]
        if len(twice):
            raise ValueError(
                f"the {name} ANOVAs hold {twice.env.iloc[0]} {twice.metric.iloc[0]} twice: "
                "one analysis per env"
            )
        sides[name] = t.sort_values(["env", "metric"]).reset_index(drop=True)
    if envs is None:
        envs = tuple(sorted(set(sides["per_run"].env) | set(sides["pseudo"].env)))
    wanted = {(e, m) for e in envs for m in HYPOTHESIS_METRICS}
    for name, t in sides.items():
        got = set(zip(t.env, t.metric, strict=True))
        if got != wanted:
            lack = sorted(f"{e} {m}" for e, m in wanted - got)
            extra = sorted(f"{e} {m}" for e, m in got - wanted)
            raise ValueError(
                f"the {name} ANOVAs lack {lack or 'nothing'} and hold {extra or 'nothing'} "
                f"beyond the plan's (one analysis per env: {', '.join(envs)})"
            )
    between = [t.df_between.to_numpy(float) for t in sides.values()]
    if not np.array_equal(*between, equal_nan=True):
        raise ValueError(
            "the two sides compare different numbers of models (df_between): the anova and "
            "anova_pseudo tables of different analyses?"
        )
    for name, t in sides.items():
        t["p_holm"] = holm(t.p.fillna(1.0))
        t["rejects"] = t.p_holm < alpha
        sides[name] = t.rename(columns={c: f"{name}_{c}" for c in t.columns[2:]})
    out = sides["per_run"].merge(sides["pseudo"], on=["env", "metric"])
    out["artefact"] = out.pseudo_rejects & ~out.per_run_rejects
    return out


#: What a run did (not what it computed on the side, like its variance signal).
BEHAVIOUR = ("cycle_reward", "eval_return", "eval_success")


def same_seed_control(
    curves: pd.DataFrame, done: pd.DataFrame, reference: str = "original"
) -> pd.DataFrame:
    """Per env, model and seed where models share seeds with ``reference``: the largest
    absolute difference from ``reference``'s run on that seed over every cycle of
    :data:`BEHAVIOUR` (NaN on both sides counts as equal, on one side as a difference; a
    cycle that one run lacks makes the difference infinite) and the differences in
    ``best_iteration`` and ``best_reward``; ``identical`` when all are exactly 0. A seed that
    only one side ran completely is listed with ``identical`` empty (None), not dropped; a
    (model, seed) with more than one complete run compares its first."""
    done = done.drop_duplicates(["env", "variant", "seed"])
    keep = curves[curves.run_dir.isin(set(done.run_dir))]
    rows = []
    for env, runs in done.groupby("env", sort=True):
        c = keep[keep.env == env]
        by_run = {r: d.set_index("cycle") for r, d in c.groupby("run_dir")}
        ref = runs[runs.variant == reference].set_index("seed")
        for (variant, seed), run in runs[runs.variant != reference].groupby(["variant", "seed"]):
            row = {"env": env, "variant": variant, "seed": seed}
            if seed not in ref.index:
                rows.append({**row, "identical": None})
                continue
            ours = by_run.get(run.run_dir.iloc[0], pd.DataFrame())
            theirs = by_run.get(ref.loc[seed, "run_dir"], pd.DataFrame())
            worst = 0.0 if ours.index.equals(theirs.index) else np.inf
            for col in BEHAVIOUR:
                if worst == np.inf or (col not in ours and col not in theirs):
                    continue
                worst = max(worst, _largest_difference(ours.get(col), theirs.get(col)))
            summary = {
                f"{k}_diff": _largest_difference(run[k], pd.Series([ref.loc[seed, k]]))
                for k in ("best_iteration", "best_reward")
            }
            identical = worst == 0.0 and all(v == 0.0 for v in summary.values())
            rows.append({**row, "max_abs_diff": worst, **summary, "identical": identical})
        for variant, v in runs[runs.variant != reference].groupby("variant"):
            for seed in sorted(set(ref.index) - set(v.seed)):  # original ran it, this model not
                rows.append({"env": env, "variant": variant, "seed": seed, "identical": None})
    columns = ["env", "variant", "seed", "max_abs_diff", "best_iteration_diff"]
    return pd.DataFrame(rows, columns=[*columns, "best_reward_diff", "identical"])


def _largest_difference(a, b) -> float:
    # max |a - b| over aligned values; NaN on both sides is equal, on one side (or a column
    # only one side has) is infinitely different, as is inf against anything but itself
    if a is None or b is None:
        return np.inf
    a, b = np.asarray(a, float), np.asarray(b, float)
    same = (np.isnan(a) & np.isnan(b)) | (a == b)
    diff = np.where(same, 0.0, np.abs(a - b))
    return float(np.where(np.isnan(diff), np.inf, diff).max(initial=0.0))


__all__ = [
    "BEHAVIOUR",
    "THESIS_TABLE1",
    "HYPOTHESIS_ENVS",
    "HYPOTHESIS_METRICS",
    "same_seed_control",
    "table1_hypotheses",
    "thesis_pseudo_replicated",
    "three_way_table1",
]
