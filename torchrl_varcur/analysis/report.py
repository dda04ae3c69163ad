"""``analyze(sweep_dir)``: tables, figures and ``report.md`` / ``report.html`` for a sweep.

The report puts the answer first: the headline figures (learning curves with 95% CIs, IQM,
performance profiles), one summary table (per variant and metric: IQM [95% CI], mean, its
difference from original and Tukey's adjusted p), and the reading in short sentences,
generated from the numbers (no hand-written conclusions). The full tables follow, folded,
each also a CSV file beside the report.
"""

from __future__ import annotations

import math
import pathlib
import warnings

import pandas as pd
from omegaconf import OmegaConf

from torchrl_varcur.analysis.collect import METRICS, collect_runs
from torchrl_varcur.analysis.document import fmt_table, write_report
from torchrl_varcur.analysis.figures import (
    box_plots,
    iqm_plot,
    learning_curves,
    performance_profile_plot,
    signal_magnitude_plot,
)
from torchrl_varcur.analysis.outcomes import outcome_table
from torchrl_varcur.analysis.plateau import above_chance_table, chance_of_success, plateau_runs
from torchrl_varcur.analysis.robust import improvement_table, iqm_table, performance_profile
from torchrl_varcur.analysis.signals import magnitude_curves, signal_table
from torchrl_varcur.analysis.stats import (
    ALPHA,
    games_howell,
    levene,
    one_way_anova,
    table1,
    tukey_hsd,
    welch_anova,
)
from torchrl_varcur.analysis.thesis import (
    same_seed_control,
    thesis_pseudo_replicated,
    three_way_table1,
)
from torchrl_varcur.records.files import atomic_write_text

REFERENCE = "original"
#: Per-cycle outcomes plotted like the cycle reward (where a sweep's runs have them).
OUTCOME_CURVES = ("cycle_success", "cycle_trapped", "touch_rate", "cube_moved")
PROFILE_TAUS = tuple(i / 20 for i in range(21))  # final evaluation success thresholds


def analyze(
    sweep_dir, out_dir=None, *, bootstrap_reps: int = 2000, pseudo_replicated: bool = False
) -> dict[str, pd.DataFrame]:
    """Collect ``sweep_dir`` and write the analysis (default ``<sweep_dir>/analysis``); returns
    the tables. ``pseudo_replicated`` adds the thesis' (wrong) statistics, every cycle an
    observation (:func:`~torchrl_varcur.analysis.stats.pseudo_replicated`), marked as such."""
    sweep_dir = pathlib.Path(sweep_dir)
    out_dir = pathlib.Path(out_dir) if out_dir is not None else sweep_dir / "analysis"
    runs, curves = collect_runs(sweep_dir)  # raises for a missing sweep_dir, before any write
    out_dir.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # statsmodels divides by zero within-group variances (tiny or saturated sweeps);
        # those cases come out as inf/NaN and the reading says so.
        warnings.simplefilter("ignore", RuntimeWarning)
        tables, figures = _analyze(sweep_dir, out_dir, runs, curves, bootstrap_reps)
        if pseudo_replicated and len(curves):
            done = runs[runs.status == "complete"]
            thesis = thesis_pseudo_replicated(curves, done, REFERENCE)
            thesis["table1_three_way"] = three_way_table1(tables["table1"], thesis["table1_pseudo"])
            thesis["same_seed"] = same_seed_control(curves, done, reference=REFERENCE)
            for name, table in thesis.items():
                tables[name] = table
                atomic_write_text(out_dir / f"{name}.csv", table.to_csv(index=False))
    blocks = _report_blocks(sweep_dir, tables, figures)
    write_report(blocks, out_dir, "Sweep report")
    return tables


def _analyze(sweep_dir, out_dir, runs, curves, bootstrap_reps):
    done = runs[runs.status == "complete"].copy()
    anova, tukey, welch, gh, t1 = [], [], [], [], []
    for env, d in done.groupby("env", sort=True):
        for metric in METRICS:
            a = one_way_anova(d, metric)
            lev = levene(d, metric)
            anova.append(
                {
                    "env": env,
                    "metric": metric,
                    **a,
                    "levene_p": lev,
                    "runs": int(d[metric].notna().sum()),
                }
            )
            tk = tukey_hsd(d, metric)
            tukey.append(tk.assign(env=env, metric=metric))
            w = welch_anova(d, metric)
            welch.append({"env": env, "metric": metric, **w, "variances_differ": bool(lev < ALPHA)})
            gh.append(games_howell(d, metric).assign(env=env, metric=metric))
            if metric == "best_iteration":
                t1.append(table1(d, tk, metric, REFERENCE).assign(env=env))
    tables = {
        "runs": runs,
        "anova": _frame(
            anova, ["env", "metric", "F", "p", "df_between", "df_within", "levene_p", "runs"]
        ),
        "tukey": _concat(
            tukey,
            ["env", "metric", "group1", "group2", "meandiff", "p_adj", "lower", "upper", "reject"],
        ),
        "table1": _concat(t1, ["env", "variant", "meandiff", "p_adj", "significant"]),
        "welch": _frame(
            welch, ["env", "metric", "F", "p", "df_between", "df_within", "variances_differ"]
        ),
        "games_howell": _concat(
            gh,
            ["env", "metric", "group1", "group2", "meandiff", "p_adj", "lower", "upper", "reject"],
        ),
        # Per env: raw scores of different tasks are not on one scale (rliable normalises).
        "iqm": pd.concat([iqm_table(done, m, bootstrap_reps) for m in METRICS], ignore_index=True)
        if len(done)
        else pd.DataFrame(),
        "profiles": performance_profile(
            done, "final_eval_success", PROFILE_TAUS, reps=bootstrap_reps
        )
        if len(done)
        else pd.DataFrame(),
        "improvement": pd.concat(
            [
                improvement_table(done, m, REFERENCE, bootstrap_reps)
                for m in ("best_reward", "final_eval_success")
            ],
            ignore_index=True,
        )
        if len(done)
        else pd.DataFrame(),
    }
    tables["groups"] = group_table(runs)
    tables["summary"] = summary_table(done, tables["iqm"], tables["tukey"])
    tables["signals"] = signal_table(curves, done, REFERENCE)
    tables["signal_curves"] = magnitude_curves(curves, done)
    tables.update(_plateau(done, curves, bootstrap_reps))
    tables["outcomes"] = outcome_table(done, REFERENCE) if len(done) else pd.DataFrame()
    for name, table in tables.items():
        atomic_write_text(out_dir / f"{name}.csv", table.to_csv(index=False))
    figures = []
    if len(curves):
        complete = curves[curves.status == "complete"]
        # The cycle reward, then the episodes' outcomes where the runs report them.
        for value in ("cycle_reward", *OUTCOME_CURVES):
            figures += learning_curves(complete, out_dir, value)
        variants = complete.groupby("env").variant.unique().to_dict()  # learning_curves' styles
        figures += signal_magnitude_plot(tables["signal_curves"], out_dir, variants)
    if len(done):
        figures += iqm_plot(tables["iqm"], out_dir)
        figures += performance_profile_plot(tables["profiles"], out_dir)
        figures += box_plots(done, out_dir)
    return tables, figures


def summary_table(done: pd.DataFrame, iqm: pd.DataFrame, tukey: pd.DataFrame) -> pd.DataFrame:
    """Per env, variant and metric: IQM [95% CI], mean, mean - original's, Tukey's adjusted p."""
    rows = []
    for (env, variant), d in done.groupby(["env", "variant"], sort=True):
        for metric in METRICS:
            ref = done[(done.env == env) & (done.variant == REFERENCE)][metric]
            row = iqm[(iqm.env == env) & (iqm.variant == variant) & (iqm.metric == metric)]
            pair = tukey[
                (tukey.env == env)
                & (tukey.metric == metric)
                & (
                    ((tukey.group1 == REFERENCE) & (tukey.group2 == variant))
                    | ((tukey.group1 == variant) & (tukey.group2 == REFERENCE))
                )
            ]
            rows.append(
                {
                    "env": env,
                    "variant": variant,
                    "metric": metric,
                    "iqm": float(row.iqm.iloc[0]) if len(row) else math.nan,
                    "ci_low": float(row.ci_low.iloc[0]) if len(row) else math.nan,
                    "ci_high": float(row.ci_high.iloc[0]) if len(row) else math.nan,
                    "mean": float(d[metric].mean()),
                    "diff_vs_original": float(d[metric].mean() - ref.mean())
                    if variant != REFERENCE and len(ref)
                    else math.nan,
                    "p_adj_vs_original": float(pair.p_adj.iloc[0]) if len(pair) else math.nan,
                    "runs": int(d[metric].notna().sum()),
                }
            )
    return pd.DataFrame(rows)


def group_table(runs: pd.DataFrame) -> pd.DataFrame:
    """The groups the statistics compare, where the realised configuration split an env or
    a variant (:func:`~torchrl_varcur.analysis.collect.label_groups`): one row per group
    with its unsplit names, the keys that split it and its number of runs."""
    columns = ["env_name", "variant_name", "env", "variant", "split_by", "runs"]
    split = runs[runs.split_by.fillna("") != ""] if len(runs) else runs
    if not len(split):
        return pd.DataFrame(columns=columns)
    table = (
        split.groupby(["env_name", "variant_name", "env", "variant", "split_by"], sort=True)
        .size()
        .rename("runs")
        .reset_index()
    )
    return table[columns]


def split_reading(groups: pd.DataFrame) -> list[str]:
    """One sentence per env split into settings, and one per variant split into groups
    (:func:`group_table`): which labels the statistics keep apart."""
    if not len(groups):
        return []
    parts = []
    for env, d in groups.groupby("env_name", sort=True):
        settings = sorted(set(d.env))
        if len(settings) > 1:
            parts.append(
                f"{env}'s runs differ in a number-changing key outside the variants: each "
                f"value is a setting analysed apart, with its own original ({', '.join(settings)})."
            )
    for (env, variant), d in groups.groupby(["env", "variant_name"], sort=True):
        labels = sorted(set(d.variant))
        if len(labels) > 1:
            parts.append(
                f"On {env}, the runs of {variant} are {len(labels)} groups, never pooled "
                f"({', '.join(labels)})."
            )
    return parts


def _frame(rows, columns) -> pd.DataFrame:
    return pd.DataFrame(rows).reindex(columns=columns)


def _concat(frames, columns) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()).reindex(
        columns=columns
    )


# ---- the report -------------------------------------------------------------------------
def _sweep_facts(path: pathlib.Path) -> list[str]:
    # A sweep's overrides (each its own item), its launcher and its preset, from multirun.yaml.
    cfg = OmegaConf.load(path)
    launcher = cfg.hydra.launcher.get("_target_", "?").rsplit(".", 1)[-1]
    return [f"`{o}`" for o in cfg.hydra.overrides.task] + [
        f"launcher: `{launcher}`",
        f"ppo preset: `{cfg.ppo.name}`, cycles: {cfg.cycles}, num_envs: {cfg.num_envs}",
    ]


def _sweep_config(sweep_dir: pathlib.Path) -> list[str]:
    """What made the runs: the sweep's ``multirun.yaml``, or, where the directory merges
    several sweeps (a study's stage and its parts, as :func:`collect_runs` merges them), each
    one in it or below it: what all share once, then each sweep's own items."""
    # By directory, the sweep itself first and each directory before those below it.
    found = sorted(
        sweep_dir.rglob("multirun.yaml"), key=lambda p: p.parent.relative_to(sweep_dir).parts
    )
    if not found:
        return ["(no multirun.yaml in it or below: not made by a Hydra sweep)"]
    facts = {p.parent.relative_to(sweep_dir).as_posix(): _sweep_facts(p) for p in found}
    if list(facts) == ["."]:
        return facts["."]
    if len(facts) == 1:
        ((where, own),) = facts.items()
        return [f"one Hydra sweep, in `{where}/`", *own]
    common = [f for f in next(iter(facts.values())) if all(f in v for v in facts.values())]
    lines = [
        f"{len(found)} Hydra sweeps (their multirun.yaml); in common: "
        + (", ".join(common) or "nothing")
    ]
    return lines + [
        f"`{where}/`: {', '.join(f for f in own if f not in common) or 'nothing else'}"
        for where, own in facts.items()
    ]


def _p(p: float) -> str:
    """``p < 0.001`` or ``p = 0.123`` (``p n/a`` when undefined)."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "p n/a"
    return "p < 0.001" if p < 1e-3 else f"p = {p:.3f}"


def reading(tables: dict[str, pd.DataFrame]) -> list[str]:
    """Short sentences generated from the tables: tests, their verdicts, differences from original."""
    runs = tables["runs"]
    counts = runs.status.value_counts().to_dict()
    parts = [
        f"The sweep has {len(runs)} runs: "
        + ", ".join(
            f"{counts.get(s, 0)} {s}"
            for s in ("complete", "duplicate", "failed", "corrupt", "incomplete", "missing")
            if counts.get(s, 0) or s in ("complete", "failed")
        )
        + "."
    ]
    parts += provenance_reading(runs)
    warning = runs["warning"] if "warning" in runs else pd.Series("", index=runs.index)
    warned = runs[(runs.status == "complete") & (warning.fillna("") != "")]
    if len(warned):
        parts.append(
            f"Warning: {len(warned)} complete runs diverged while staying finite "
            f"(summary.json's warnings): "
            + "; ".join(f"{r.run_dir}: {r.warning}" for r in warned.head(5).itertuples())
            + ("; ..." if len(warned) > 5 else "")
            + "."
        )
    parts += split_reading(tables.get("groups", pd.DataFrame()))
    for row in tables["anova"].itertuples():
        where = f"On {row.env}, {row.metric}"
        if row.df_between < 1:
            parts.append(f"{where}: one variant only, so there is nothing to compare it with.")
            continue
        if not math.isfinite(row.F):
            parts.append(
                f"{where}: the F test is undefined (no variation within variants, or one run "
                "per variant)."
            )
            continue
        verdict = (
            "differs between variants" if row.p < ALPHA else "shows no difference between variants"
        )
        parts.append(
            f"{where} {verdict} (one-way ANOVA, F({row.df_between}, {row.df_within}) = "
            f"{row.F:.2f}, {_p(row.p)})."
        )
        if isinstance(row.levene_p, float) and row.levene_p < ALPHA:
            parts.append(
                f"Its group variances differ (Brown-Forsythe {_p(row.levene_p)}): Welch's "
                "ANOVA and Games-Howell are below."
            )
    summary = tables.get("summary", pd.DataFrame())
    for (env, metric), d in summary.groupby(["env", "metric"], sort=True) if len(summary) else []:
        sig = d[d.p_adj_vs_original < ALPHA]
        unit = " cycles" if metric == "best_iteration" else ""
        if len(sig):
            desc = ", ".join(
                f"{r.variant} ({r.diff_vs_original:+.3g}{unit}, {_p(r.p_adj_vs_original)})"
                for r in sig.itertuples()
            )
            parts.append(f"Against original on {env}, {metric} differs for {desc} (Tukey HSD).")
        elif (d.variant != REFERENCE).any() and (d.variant == REFERENCE).any():
            parts.append(f"Against original on {env}, no variant's {metric} differs (Tukey HSD).")
    df = tables["anova"].df_within
    if len(df):
        parts.append(
            f"Each test uses one observation per run (residual df = runs - groups, here "
            f"{int(df.max())}); the thesis' tables had about 9,600 residual degrees of freedom "
            "for a few hundred runs: pseudo-replication, which overstates significance."
        )
    return parts


def provenance_reading(runs: pd.DataFrame) -> list[str]:
    """Which commits and CPUs the complete runs came from, with a warning where one sweep
    mixes them: numbers repeat bit for bit only with the same code on the same CPU type."""
    done = runs[runs.status == "complete"]
    if not len(done) or "commit" not in done:
        return []
    parts = []
    for column, what in (("commit", "commits"), ("cpu", "CPUs")):
        counts = done[column].fillna("unrecorded").value_counts()
        listed = ", ".join(f"{value} ({n} runs)" for value, n in counts.items())
        if len(counts) == 1:
            parts.append(f"Every complete run came from one {what[:-1]}: {listed}.")
        else:
            parts.append(
                f"Warning: the runs come from {len(counts)} {what}: {listed}. Runs repeat bit "
                "for bit only with the same code on the same CPU type; across them they agree "
                "statistically."
            )
    return parts


def plain_reading(tables: dict[str, pd.DataFrame]) -> str:
    """:func:`reading` as one paragraph (what ``examples/analyze.py`` prints)."""
    return " ".join(reading(tables))


def _summary_display(summary: pd.DataFrame) -> pd.DataFrame:
    """The summary as a reader wants it: one row per variant, a column block per metric."""
    if not len(summary):
        return summary
    rows = []
    one_env = summary.env.nunique() == 1
    for (env, variant), d in summary.groupby(["env", "variant"], sort=True):
        row = {"variant": variant} if one_env else {"env": env, "variant": variant}
        row["runs"] = int(d.runs.max())
        for r in d.itertuples():
            row[f"{r.metric} IQM [95% CI]"] = f"{r.iqm:.3g} [{r.ci_low:.3g}, {r.ci_high:.3g}]"
            row[f"{r.metric} mean"] = f"{r.mean:.3g}"
            row[f"{r.metric} vs original"] = (
                ""
                if variant == REFERENCE
                else f"{r.diff_vs_original:+.3g} ({_p(r.p_adj_vs_original)})"
            )
        rows.append(row)
    return pd.DataFrame(rows)


def _report_blocks(sweep_dir, tables, figures) -> list[tuple[str, object]]:
    runs = tables["runs"]
    cells = runs.pivot_table(
        index=["env", "variant"], columns="status", values="run_dir", aggfunc="count", fill_value=0
    )
    cells.columns.name = None
    bad = runs[runs.status != "complete"][["run_dir", "env", "variant", "seed", "status", "error"]]
    headline = [f for f in figures if not f.startswith("boxes_")]
    details = [
        ("One-way ANOVA (one observation per run)", "anova", tables["anova"]),
        (
            "Table 1 of the thesis: best_iteration against original (Tukey HSD)",
            "table1",
            tables["table1"],
        ),
        ("Tukey HSD, significant pairs", "tukey", _significant(tables["tukey"])),
        ("Welch's ANOVA (unequal variances)", "welch", tables["welch"]),
        ("Games-Howell, significant pairs", "games_howell", _significant(tables["games_howell"])),
        ("IQM with 95% stratified bootstrap CIs", "iqm", tables["iqm"]),
        ("Probability of improvement over original", "improvement", tables["improvement"]),
        ("Performance profiles (final evaluation success)", "profiles", tables["profiles"]),
    ]
    blocks = [
        ("h1", f"Sweep report: {sweep_dir.name}"),
        ("list", _sweep_config(sweep_dir)),
        ("h2", "Answer"),
        *[("img", f) for f in headline],
        ("table", _summary_display(tables["summary"])),
        ("list", reading(tables)),
        ("h3", "Runs that solved the task (and ended trapped), against original (Fisher)"),
        ("table", fmt_table(tables["outcomes"].dropna(axis=1, how="all"))),
        ("h3", "The signal over training (mean variance_bonus_mean) and the cost (wall time)"),
        ("table", fmt_table(tables["signals"])),
        ("h2", "Runs"),
        ("table", cells.reset_index()),
    ]
    if len(tables["groups"]):
        blocks += [
            ("h3", "Groups split by a number-changing key (analysed apart)"),
            ("table", tables["groups"]),
        ]
    if len(bad):
        blocks += [("h3", "Failed, corrupt, incomplete and missing runs"), ("table", bad)]
    if "plateau_runs" in tables and len(tables["above_chance"]):
        chance = tables["above_chance"].chance.iloc[0]
        blocks += [
            ("h2", "The Push plateau: touches late in training, runs above chance"),
            (
                "p",
                f"Chance: {chance:.4f}, the success rate of a policy that never moves the cube "
                "(the goal drawn within 5 cm of the cube's start). A run is above chance when "
                "its final evaluation's successes have a one-sided binomial p below 0.05 "
                "against it; Fisher's exact test of those counts against original "
                "(two-sided), Holm-adjusted. Touch rate and cube movement: the means of each "
                "run's last 100 cycles (empty for shorter runs).",
            ),
            ("table", fmt_table(tables["above_chance"])),
            ("table", fmt_table(tables["plateau_welch"])),
            ("table", fmt_table(_significant(tables["plateau_games_howell"]))),
            ("table", fmt_table(tables["plateau_iqm"])),
            ("table", fmt_table(tables["plateau_improvement"])),
        ]
    if len(tables.get("plateau_skipped", [])):
        blocks += [
            ("p", "Push runs left out of the plateau tables (no eval_episodes recorded):"),
            ("table", tables["plateau_skipped"]),
        ]
    if "anova_pseudo" in tables:
        blocks += [
            ("h2", "The thesis' method, which is wrong: each run counted once per cycle"),
            (
                "p",
                "Pseudo-replication: each run's best_iteration and best_reward counted once "
                "per cycle, as the thesis' tables did (residual df = runs x cycles - groups). "
                "Those copies are one observation, not many: these p-values overstate "
                "significance and are shown only to reproduce the thesis' numbers. The tests "
                "above, one observation per run, are the ones to read.",
            ),
            ("table", fmt_table(tables["anova_pseudo"])),
            ("table", fmt_table(tables["table1_pseudo"])),
            ("h3", "The thesis' Table 1 beside ours"),
            (
                "p",
                "Each model's mean difference from original in best_iteration: the thesis' "
                "(500 cycles; 20 runs as it states, 10 as its code ran; its significance); "
                "ours with one observation per run (Tukey HSD); and the thesis' method on our "
                "runs (each run's best_iteration once per cycle). The means are the same; only "
                "the middle p-values are a valid test.",
            ),
            ("table", fmt_table(tables["table1_three_way"])),
        ]
        if len(tables["same_seed"]):
            same = tables["same_seed"]
            blocks += [
                ("h3", "Models on original's seeds: did they behave as original?"),
                (
                    "p",
                    f"{int(same.identical.eq(True).sum())} of {len(same)} runs equal "
                    "original's run on the same seed in every cycle reward, evaluation, "
                    "best_iteration and best_reward (the as-run form must: its variance term "
                    "never reaches the gradient); a run without original's on its seed, or the "
                    "other way round, is listed with identical empty.",
                ),
                ("table", fmt_table(same)),
            ]
    blocks += [("h2", "Full tables")]
    blocks += [("details", (title, f"{name}.csv", table)) for title, name, table in details]
    blocks += [("h2", "Runs per variant (the thesis' Figure 6)")]
    blocks += [("img", f) for f in figures if f.startswith("boxes_")]
    return blocks


def _plateau(done: pd.DataFrame, curves: pd.DataFrame, reps: int) -> dict[str, pd.DataFrame]:
    """Runs of PandaPushDense at its defaults (the env label unsplit: chance is computed for
    its ranges) with a cycle ``touch_rate``: the plateau study's per-run outcomes, runs above
    chance with Fisher's test, Welch's ANOVA and Games-Howell on the last 100 cycles' touch
    rate, the final evaluation's touch rate and final success, and the late touch rate's IQM
    and probability of improvement (:mod:`~torchrl_varcur.analysis.plateau`). Runs without a
    recorded ``eval_episodes`` are listed in ``plateau_skipped``. Empty elsewhere."""
    push = done[done.env == "PandaPushDense"]
    if not len(push) or "touch_rate" not in curves:
        return {}
    skipped = push[push.eval_episodes.isna()]
    push = push[push.eval_episodes.notna()]
    if not len(push):
        return {"plateau_skipped": skipped[["run_dir", "variant", "seed"]]}
    chance = chance_of_success()
    per_run = pd.concat(
        [
            plateau_runs(d, curves, chance, int(episodes))
            for episodes, d in push.groupby("eval_episodes")
        ],
        ignore_index=True,
    )
    welch, gh = [], []
    for env, d in per_run.groupby("env", sort=True):
        for metric in ("touch_rate_last", "final_eval_touch_rate", "final_eval_success"):
            welch.append({"env": env, "metric": metric, **welch_anova(d, metric)})
            gh.append(games_howell(d, metric).assign(env=env, metric=metric))
    return {
        "plateau_runs": per_run,
        "plateau_skipped": skipped[["run_dir", "variant", "seed"]],
        "above_chance": above_chance_table(per_run, REFERENCE).assign(chance=chance),
        "plateau_welch": pd.DataFrame(welch),
        "plateau_games_howell": pd.concat(gh, ignore_index=True),
        "plateau_iqm": iqm_table(per_run, "touch_rate_last", reps),
        "plateau_improvement": improvement_table(per_run, "touch_rate_last", REFERENCE, reps),
    }


def _significant(pairs: pd.DataFrame) -> pd.DataFrame:
    """The rows of a pairwise table whose test rejects (the empty table as it is)."""
    return pairs[pairs.reject.astype(bool)] if len(pairs) else pairs
