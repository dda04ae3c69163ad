"""``analyze(sweep_dir)``: tables, figures and ``report.md`` / ``report.html`` for a sweep.

The report's reading of the results is generated from the numbers (no hand-written
conclusions): which tests reject at alpha = 0.05, and which variants differ from original.
"""

from __future__ import annotations

import html
import math
import pathlib
import warnings

import pandas as pd
from omegaconf import OmegaConf

from torchrl_varcur.analysis.collect import METRICS, collect_runs
from torchrl_varcur.analysis.figures import box_plots, iqm_plot, learning_curves
from torchrl_varcur.analysis.robust import improvement_table, iqm_table
from torchrl_varcur.analysis.stats import (
    ALPHA,
    games_howell,
    levene,
    one_way_anova,
    table1,
    tukey_hsd,
    welch_anova,
)
from torchrl_varcur.trainers.checkpoint import atomic_write_text

REFERENCE = "original"


def analyze(sweep_dir, out_dir=None, *, bootstrap_reps: int = 2000) -> dict[str, pd.DataFrame]:
    """Collect ``sweep_dir`` and write the analysis (default ``<sweep_dir>/analysis``); returns the tables."""
    sweep_dir = pathlib.Path(sweep_dir)
    out_dir = pathlib.Path(out_dir) if out_dir is not None else sweep_dir / "analysis"
    out_dir.mkdir(parents=True, exist_ok=True)
    runs, curves = collect_runs(sweep_dir)
    with warnings.catch_warnings():
        # statsmodels divides by zero within-group variances (tiny or saturated sweeps);
        # those cases come out as inf/NaN and the reading says so.
        warnings.simplefilter("ignore", RuntimeWarning)
        tables, figures = _analyze(sweep_dir, out_dir, runs, curves, bootstrap_reps)
    blocks = _report_blocks(sweep_dir, tables, figures)
    atomic_write_text(out_dir / "report.md", _markdown(blocks))
    atomic_write_text(out_dir / "report.html", _html(blocks))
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
        "iqm": pd.concat(
            [iqm_table(done, m, bootstrap_reps) for m in ("best_reward", "final_eval_success")],
            ignore_index=True,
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
    for name, table in tables.items():
        atomic_write_text(out_dir / f"{name}.csv", table.to_csv(index=False))
    figures = []
    if len(curves):
        figures += learning_curves(curves[curves.status == "complete"], out_dir)
    if len(done):
        figures += box_plots(done, out_dir)
        figures += iqm_plot(tables["iqm"], out_dir)
    return tables, figures


def _frame(rows, columns) -> pd.DataFrame:
    return pd.DataFrame(rows).reindex(columns=columns)


def _concat(frames, columns) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()).reindex(
        columns=columns
    )


# ---- the report -------------------------------------------------------------------------
def _sweep_config(sweep_dir: pathlib.Path) -> list[str]:
    path = sweep_dir / "multirun.yaml"
    if not path.is_file():
        return ["(no multirun.yaml: not a Hydra sweep directory)"]
    cfg = OmegaConf.load(path)
    lines = [f"`{o}`" for o in cfg.hydra.overrides.task]
    launcher = cfg.hydra.launcher.get("_target_", "?").rsplit(".", 1)[-1]
    return lines + [
        f"launcher: `{launcher}`",
        f"ppo preset: `{cfg.ppo.name}`, cycles: {cfg.cycles}, num_envs: {cfg.num_envs}",
    ]


def _p(p: float) -> str:
    """``p < 0.001`` or ``p = 0.123`` (``p n/a`` when undefined)."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "p n/a"
    return "p < 0.001" if p < 1e-3 else f"p = {p:.3f}"


def plain_reading(tables: dict[str, pd.DataFrame]) -> str:
    """One paragraph, generated from the tables: tests, their verdicts, differences from original."""
    runs = tables["runs"]
    counts = runs.status.value_counts().to_dict()
    parts = [
        f"The sweep has {len(runs)} runs: "
        + ", ".join(
            f"{counts.get(s, 0)} {s}" for s in ("complete", "failed", "incomplete", "missing")
        )
        + "."
    ]
    for row in tables["anova"].itertuples():
        if not math.isfinite(row.F):
            parts.append(
                f"On {row.env}, {row.metric} has no variation within variants (or too few runs): "
                "the F test is undefined."
            )
            continue

        verdict = (
            "differs significantly between variants"
            if row.p < ALPHA
            else "shows no significant difference between variants"
        )
        parts.append(
            f"On {row.env}, {row.metric} {verdict} (one-way ANOVA, F({row.df_between}, {row.df_within}) = {row.F:.2f}, {_p(row.p)})"
            + (
                f"; group variances differ (Brown-Forsythe {_p(row.levene_p)}), so Welch's ANOVA and Games-Howell are reported too."
                if row.levene_p < ALPHA
                else "."
            )
        )
    t1 = tables["table1"]
    for env, d in t1.groupby("env"):
        sig = d[d.significant]
        if len(sig):
            desc = ", ".join(f"{r.variant} ({r.meandiff:+.1f} cycles)" for r in sig.itertuples())
            parts.append(
                f"Against original on {env}, Tukey HSD finds best_iteration significantly different for {desc}."
            )
        else:
            parts.append(
                f"Against original on {env}, Tukey HSD finds no variant whose best_iteration differs significantly."
            )
    tukey = tables["tukey"]
    for (env, metric), d in tukey.groupby(["env", "metric"]):
        if metric == "best_iteration":
            continue
        vs = d[d.reject.astype(bool) & ((d.group1 == "original") | (d.group2 == "original"))]
        if len(vs):
            # meandiff = mean(group2) - mean(group1): orient it as variant - original.
            desc = ", ".join(
                f"{r.group2 if r.group1 == 'original' else r.group1} "
                f"({(r.meandiff if r.group1 == 'original' else -r.meandiff):+.3g})"
                for r in vs.itertuples()
            )
            parts.append(
                f"Tukey HSD: {metric} on {env} differs significantly from original for {desc}."
            )
    df = tables["anova"].df_within
    if len(df):
        parts.append(
            f"Each test uses one observation per run (residual df = runs - groups, here {int(df.max())}); "
            "the thesis' tables had about 9,600 residual degrees of freedom for a few hundred runs, i.e. "
            "pseudo-replicated observations, which overstates significance."
        )
    return " ".join(parts)


def _report_blocks(sweep_dir, tables, figures) -> list[tuple[str, object]]:
    runs = tables["runs"]
    cells = runs.pivot_table(
        index=["env", "variant"], columns="status", values="run_dir", aggfunc="count", fill_value=0
    )
    bad = runs[runs.status != "complete"][["run_dir", "env", "variant", "seed", "status", "error"]]
    blocks = [
        ("h1", f"Sweep report: {sweep_dir.name}"),
        ("h2", "Configuration"),
        ("list", _sweep_config(sweep_dir)),
        ("h2", "Reading"),
        ("p", plain_reading(tables)),
        ("h2", "Runs per cell"),
        ("table", cells.reset_index()),
    ]
    if len(bad):
        blocks += [("h2", "Failed, incomplete and missing runs"), ("table", bad)]
    blocks += [
        ("h2", "One-way ANOVA (one observation per run)"),
        ("table", tables["anova"]),
        ("h2", "Table 1: best_iteration, mean difference from original (Tukey HSD)"),
        ("table", tables["table1"]),
        ("h2", "Tukey HSD, all pairs"),
        ("p", "Full table: `tukey.csv`. Significant pairs:"),
        ("table", _significant(tables["tukey"])),
        ("h2", "Welch's ANOVA and Games-Howell (unequal variances)"),
        ("table", tables["welch"]),
        ("p", "Games-Howell significant pairs (full table: `games_howell.csv`):"),
        ("table", _significant(tables["games_howell"])),
        ("h2", "Robust aggregates (rliable style)"),
        (
            "p",
            "Interquartile mean with 95% stratified bootstrap CIs, and probability of improvement over original.",
        ),
        ("table", tables["iqm"]),
        ("table", tables["improvement"]),
        ("h2", "Figures"),
    ]
    blocks += [("img", f) for f in figures]
    return blocks


def _significant(pairs: pd.DataFrame) -> pd.DataFrame:
    """The rows of a pairwise table whose test rejects (the empty table as it is)."""
    return pairs[pairs.reject.astype(bool)] if len(pairs) else pairs


def _fmt_table(df: pd.DataFrame) -> pd.DataFrame:
    return df.map(lambda v: f"{v:.4g}" if isinstance(v, float) else v) if len(df) else df


def _markdown(blocks) -> str:
    out = []
    for kind, content in blocks:
        if kind == "h1":
            out.append(f"# {content}\n")
        elif kind == "h2":
            out.append(f"## {content}\n")
        elif kind == "p":
            out.append(f"{content}\n")
        elif kind == "list":
            out.append("\n".join(f"* {c}" for c in content) + "\n")
        elif kind == "table":
            out.append(
                (_fmt_table(content).to_markdown(index=False) if len(content) else "(none)") + "\n"
            )
        elif kind == "img":
            out.append(f"![{content}]({content})\n")
    return "\n".join(out)


def _html(blocks) -> str:
    body = []
    for kind, content in blocks:
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{html.escape(content)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{html.escape(content)}</p>")
        elif kind == "list":
            body.append("<ul>" + "".join(f"<li>{html.escape(c)}</li>" for c in content) + "</ul>")
        elif kind == "table":
            body.append(
                _fmt_table(content).to_html(index=False) if len(content) else "<p>(none)</p>"
            )
        elif kind == "img":
            body.append(f'<img src="{html.escape(content)}" style="max-width:100%">')
    style = "body{font-family:sans-serif;max-width:1100px;margin:auto} table{border-collapse:collapse} td,th{padding:2px 6px;border:1px solid #ccc}"
    return f"<!doctype html><html><head><meta charset='utf-8'><style>{style}</style></head><body>{''.join(body)}</body></html>\n"
