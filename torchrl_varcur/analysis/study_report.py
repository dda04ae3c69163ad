"""A pre-registered study's report: the answer first, from the confirmation runs only.

``study_report(records, out_dir, budget)`` reads the study's records (``<records>/screening``,
``<records>/confirmation`` and, if present, ``<records>/sparse``: each a directory of Hydra
sweeps, merged) and writes the tables (CSV), the figures (PNG + SVG) and ``report.md`` /
``report.html`` to ``out_dir``. Screening only picks each variant's coefficient
(:func:`~torchrl_varcur.analysis.study.select_coefficients`); the tests are on the
confirmation runs, which screening never saw; the sparse task is exploratory.
"""

from __future__ import annotations

import math
import pathlib
import warnings

import numpy as np
import pandas as pd

from torchrl_varcur.analysis.collect import collect_runs
from torchrl_varcur.analysis.document import fmt_table, write_report
from torchrl_varcur.analysis.figures import (
    learning_curves,
    new_figure,
    save_figure,
    series_style,
)
from torchrl_varcur.analysis.outcomes import outcome_table, trapped
from torchrl_varcur.analysis.robust import improvement_table, iqm_table
from torchrl_varcur.analysis.stats import ALPHA
from torchrl_varcur.analysis.study import (
    REFERENCE,
    frames_to_solve,
    paired_mcnemar,
    select_coefficients,
    signal_places,
    signal_scale,
    solved_differences,
    solved_fractions,
    strength,
    survival,
)
from torchrl_varcur.records.files import atomic_write_text

STAGES = ("screening", "confirmation", "sparse")


def _display(runs: pd.DataFrame) -> pd.Series:
    """``evad (c3=0.3)``, ``original_entropy (c2=0.03)``, ``rnd (c_int=1)``, ``original``."""
    coeff = strength(runs)
    name = np.where(
        runs.variant_name == "original_entropy",
        "c2",
        np.where(runs.variant_name == "rnd", "c_int", "c3"),
    )
    return pd.Series(
        [
            v if math.isnan(c) else f"{v} ({n}={c:g})"
            for v, c, n in zip(runs.variant_name, coeff, name, strict=True)
        ],
        index=runs.index,
    )


def _load(records: pathlib.Path, stage: str):
    path = records / stage
    if not path.is_dir():
        return None, None
    runs, curves = collect_runs(path)
    runs["label"] = _display(runs)
    return runs, curves


def study_tables(records, budget: int) -> dict[str, pd.DataFrame]:
    """Every table of the report (module docstring), keyed by its CSV name."""
    records = pathlib.Path(records)
    screening, _ = _load(records, "screening")
    confirmation, curves = _load(records, "confirmation")
    if screening is None or confirmation is None:
        raise FileNotFoundError(f"{records} needs screening/ and confirmation/ records")
    tables = {"screening_runs": screening, "confirmation_runs": confirmation}
    tables["selection"] = select_coefficients(screening)
    done = confirmation[confirmation.status == "complete"]
    screened = screening[screening.status == "complete"]
    chosen = tables["selection"][tables["selection"].selected]
    keep = screened.assign(c=strength(screened)).merge(
        chosen[["variant_name", "coefficient"]], on="variant_name"
    )
    keep = keep[(keep.c == keep.coefficient) | (keep.c.isna() & keep.coefficient.isna())]
    tables["solved"] = pd.concat(
        [solved_fractions(keep, "screening"), solved_fractions(done, "confirmation")],
        ignore_index=True,
    )
    tables["outcomes"] = outcome_table(done, REFERENCE)
    tables["mcnemar"] = paired_mcnemar(done)
    if "final_eval_trapped" in done and done.final_eval_trapped.notna().any():
        tables["mcnemar_trapped"] = paired_mcnemar(done, outcome=trapped)
    tables["differences"] = solved_differences(done)
    tables["iqm"] = iqm_table(done, "final_eval_success")
    tables["improvement"] = improvement_table(done, "final_eval_success", REFERENCE)
    budget_frames = int(done.frames.max()) if len(done) else 0
    tables["frames_to_solve"] = frames_to_solve(curves, done, budget_frames)
    tables["survival"], tables["logrank"] = survival(
        tables["frames_to_solve"], budget_frames=budget_frames
    )
    tables["signals"] = signal_places(curves, done)
    tables["signal_scale"] = signal_scale(curves, done)
    tables["headline"] = headline_table(tables, done)
    sparse, sparse_curves = _load(records, "sparse")
    if sparse is not None:
        sdone = sparse[sparse.status == "complete"]
        tables["sparse_runs"] = sparse
        tables["sparse_outcomes"] = outcome_table(sdone, REFERENCE)
        tables["sparse_mcnemar"] = paired_mcnemar(sdone)
    tables["budget"] = pd.DataFrame([{"cycles": budget, "frames": budget_frames}])
    return tables


def headline_table(tables: dict, done: pd.DataFrame) -> pd.DataFrame:
    """One row per confirmed variant: its coefficient, screening and confirmation counts, the
    tests against original (Holm-adjusted) and the IQM of final success."""
    labels = done.drop_duplicates("variant").set_index("variant").label
    rows = []
    out = tables["outcomes"].set_index("variant")
    mc = tables["mcnemar"].set_index("variant") if len(tables["mcnemar"]) else None
    mct = tables.get("mcnemar_trapped")
    mct = mct.set_index("variant") if mct is not None and len(mct) else None
    lr = tables["logrank"].set_index("variant") if len(tables["logrank"]) else None
    iqm = tables["iqm"].set_index("variant")
    pi = tables["improvement"].set_index("variant") if len(tables["improvement"]) else None
    diff = tables["differences"].set_index("variant") if len(tables["differences"]) else None
    screen = tables["solved"][tables["solved"].stage == "screening"].set_index("variant_name")
    for variant in out.index:
        o, name = out.loc[variant], done[done.variant == variant].variant_name.iloc[0]
        s = screen.loc[name] if name in screen.index else None
        rows.append(
            {
                "variant": labels[variant],
                "screening solved": f"{int(s.solved)}/{int(s.runs)}" if s is not None else "",
                "solved": f"{int(o.solved)}/{int(o.runs)}",
                "trapped": f"{int(o.trapped)}/{int(o.runs)}" if "trapped" in o else "",
                "solved - original [95% CI, unadjusted]": f"{diff.loc[variant, 'difference']:+.2f} "
                f"[{diff.loc[variant, 'diff_ci_low']:+.2f}, {diff.loc[variant, 'diff_ci_high']:+.2f}]"
                if diff is not None and variant in diff.index
                else "",
                "Fisher p (Holm)": o.fisher_p_holm,
                "McNemar p (Holm)": mc.loc[variant, "mcnemar_p_holm"]
                if mc is not None and variant in mc.index
                else math.nan,
                "trapped Fisher p (Holm)": o.get("trapped_fisher_p_holm", math.nan),
                "trapped McNemar p (Holm)": mct.loc[variant, "mcnemar_p_holm"]
                if mct is not None and variant in mct.index
                else math.nan,
                "log-rank p (Holm)": lr.loc[variant, "logrank_p_holm"]
                if lr is not None and variant in lr.index
                else math.nan,
                "IQM final success [95% CI]": f"{iqm.loc[variant, 'iqm']:.2f} "
                f"[{iqm.loc[variant, 'ci_low']:.2f}, {iqm.loc[variant, 'ci_high']:.2f}]",
                "P(better than original) [95% CI]": f"{pi.loc[variant, 'p_improvement']:.2f} "
                f"[{pi.loc[variant, 'ci_low']:.2f}, {pi.loc[variant, 'ci_high']:.2f}]"
                if pi is not None and variant in pi.index
                else "",
                "_solved": int(o.solved),
            }
        )
    table = pd.DataFrame(rows)
    # original first, then by solved runs (most first).
    order = (table.variant != REFERENCE).astype(int) * 1000 - table._solved
    return table.loc[order.sort_values(kind="stable").index].drop(columns="_solved")


def answer(tables: dict) -> list[str]:
    """The answer in sentences, generated from the confirmation's tests."""
    out = tables["outcomes"]
    conf = tables["confirmation_runs"]
    labels = conf.drop_duplicates("variant").set_index("variant").label
    ref = out[out.variant == REFERENCE]
    parts = []
    if not len(ref):
        return ["The confirmation has no original runs: nothing to compare with."]
    ref = ref.iloc[0]
    parts.append(
        f"Plain PPO (original) solved {int(ref.solved)} of {int(ref.runs)} confirmation runs"
        + (
            f" and ended trapped at the decoy in {int(ref.trapped)}."
            if pd.notna(ref.get("trapped"))
            else "."
        )
    )
    others = out[out.variant != REFERENCE]
    better = others[(others.fisher_p_holm < ALPHA) & (others.solved_frac > ref.solved_frac)]
    worse = others[(others.fisher_p_holm < ALPHA) & (others.solved_frac < ref.solved_frac)]
    mc = tables["mcnemar"]
    paired = mc[mc.mcnemar_p_holm < ALPHA] if len(mc) else mc

    def name(v):
        return labels.get(v, v)

    if len(better):
        parts.append(
            "Solved significantly more often than original (Fisher's exact test, Holm-adjusted "
            f"over {len(others)} variants, alpha {ALPHA}): "
            + ", ".join(
                f"{name(r.variant)} ({r.solved}/{r.runs}, p = {r.fisher_p_holm:.3g})"
                for r in better.itertuples()
            )
            + "."
        )
    else:
        top = others.sort_values("solved", ascending=False).head(3)
        parts.append(
            f"No variant solved significantly more runs than original (Fisher's exact test, "
            f"Holm-adjusted over {len(others)} variants, alpha {ALPHA}); the most solved: "
            + ", ".join(
                f"{name(r.variant)} {r.solved}/{r.runs} (adjusted p = {r.fisher_p_holm:.2g})"
                for r in top.itertuples()
            )
            + "."
        )
    if len(worse):
        parts.append(
            "Significantly fewer: "
            + ", ".join(f"{name(r.variant)} ({r.solved}/{r.runs})" for r in worse.itertuples())
            + "."
        )
    parts.append(
        "Paired by seed (exact McNemar, Holm-adjusted): "
        + (
            ", ".join(
                f"{name(r.variant)} differs from original (solved where original did not on "
                f"{r.variant_only} seeds, the reverse on {r.reference_only}; p = "
                f"{r.mcnemar_p_holm:.3g})"
                for r in paired.itertuples()
            )
            if len(paired)
            else "no variant differs from original"
        )
        + "."
    )
    parts += _trapped(tables, others, ref, name)
    parts += _reach(tables["differences"], ref)
    return parts


def _trapped(tables: dict, others: pd.DataFrame, ref, name) -> list[str]:
    """The secondary outcome in a sentence: the variants that ended trapped at the decoy
    significantly more or less often than original (Fisher, Holm; and paired by seed)."""
    if pd.isna(ref.get("trapped")) or not others.trapped_fisher_p_holm.notna().any():
        return []  # a task without a decoy
    mct = tables.get("mcnemar_trapped")
    mc = mct.set_index("variant").mcnemar_p_holm if mct is not None and len(mct) else pd.Series()
    rows = others.assign(mcnemar=others.variant.map(mc))
    differ = rows[(rows.trapped_fisher_p_holm < ALPHA) | (rows.mcnemar < ALPHA)]
    head = (
        f"Trapped at the decoy (secondary), against original's {int(ref.trapped)}/{int(ref.runs)} "
        f"(Fisher's exact test and, paired by seed, the exact McNemar test, each Holm-adjusted "
        f"over {len(others)} variants): "
    )
    if not len(differ):
        return [head + "no variant differs in either test."]

    def p(value):
        return f"p = {value:.2g}" if value < ALPHA else f"not significant (p = {value:.2g})"

    said = ", ".join(
        f"{name(r.variant)} {'less' if r.trapped_frac < ref.trapped_frac else 'more'} often "
        f"({r.trapped}/{r.runs}; Fisher {p(r.trapped_fisher_p_holm)}, McNemar {p(r.mcnemar)})"
        for r in differ.itertuples()
    )
    return [head + said + "; no other variant differs in either test."]


#: A signal whose normalised std over the second half of training is below this ran at
#: under a tenth of the strength its coefficient names.
WEAK_SCALE = 0.1


def signal_reading(tables: dict, labels: dict) -> list[str]:
    """Where the signal is large and how large it stayed, in sentences (exploratory, added
    after the plan): per variant the signal at the decoy and at the goal relative to
    elsewhere, and the variants whose normalised std fell below :data:`WEAK_SCALE`."""
    out = []
    places = tables["signals"]
    if len(places) and places.decoy_over_elsewhere.notna().any():
        out.append(
            "Where it is large (mean over training, relative to steps ending elsewhere; > 1 at "
            "the decoy draws the policy there): "
            + "; ".join(
                f"{labels.get(r.variant, r.variant)} x{r.decoy_over_elsewhere:.2f} at the decoy, "
                f"x{r.goal_over_elsewhere:.2f} at the goal"
                for r in places.sort_values("decoy_over_elsewhere").itertuples()
            )
            + "."
        )
    scale = tables.get("signal_scale")
    if scale is not None and len(scale):
        weak = scale[scale.std_second_half < WEAK_SCALE].sort_values("std_second_half")
        out.append(
            "How large it stayed (exploratory, added after the plan): bonus_norm=running_std "
            "(and rnd's own reward normaliser, TorchRL's RNDTransform) divides by the std of "
            "every signal seen since the start, so a signal that shrinks after the first "
            "rollouts shrinks after normalisation too. "
            + (
                f"Over the second half of training the normalised std was below {WEAK_SCALE:g} "
                "(at the first cycle it is about 1) for "
                + ", ".join(
                    f"{labels.get(r.variant, r.variant)} ({r.std_second_half:.3f})"
                    for r in weak.itertuples()
                )
                + ": these ran at a small fraction of the strength their coefficient names."
                if len(weak)
                else f"Every signal's normalised std stayed above {WEAK_SCALE:g}."
            )
        )
    return out


def _reach(diff: pd.DataFrame, ref) -> list[str]:
    """How far the solved-count tests reach (exploratory): per run count, the fewest solved
    runs Fisher's test could tell from original's, and the intervals' typical half-width."""
    if not len(diff):
        return []
    head = "Exploratory, added after the plan (how far the tests reach, not a test): "
    if int(ref.solved) == int(ref.runs):
        return [head + "original solved every run; no variant could do better."]
    reach = []
    for runs, d in diff.groupby("runs", sort=True):
        first, last = d.detectable_first.iloc[0], d.detectable_last.iloc[0]
        if math.isnan(last):
            reach.append(f"with {runs} runs no count could be told from chance")
            continue
        reach.append(
            f"with {runs} runs a variant would have had to solve at least "
            + (f"{int(first)}" if not math.isnan(first) else "more than all")
            + f" of {runs} for Holm's procedure to reject anything (its first step, alpha / "
            f"{int(d.variants.iloc[0])}), and at least {int(last)} even if every other variant "
            "had been rejected (its last step, alpha)"
        )
    half = ((diff.diff_ci_high - diff.diff_ci_low) / 2).median()
    return [
        head
        + f"against original's {int(ref.solved)}/{int(ref.runs)}, "
        + "; ".join(reach)
        + f". The unadjusted 95% intervals (Newcombe) of the difference in solved fraction "
        f"are about +-{half:.2f} wide (median half-width)."
    ]


def _solved_plot(solved: pd.DataFrame, out_dir) -> str:
    """Solved fraction per variant with Wilson 95% CIs, screening (selected coefficient) and
    confirmation side by side; original's confirmation fraction as a dashed line."""
    conf = solved[solved.stage == "confirmation"].sort_values("fraction")
    names = list(conf.variant_name)
    labels = dict(zip(conf.variant_name, conf.label, strict=True))
    fig, ax = new_figure(figsize=(7.5, 0.42 * len(names) + 1.6))
    for offset, stage, marker in ((0.17, "screening", "s"), (-0.17, "confirmation", "o")):
        d = solved[solved.stage == stage].set_index("variant_name").reindex(names)
        y = np.arange(len(names)) + offset
        ax.errorbar(
            d.fraction,
            y,
            xerr=[d.fraction - d.ci_low, d.ci_high - d.fraction],
            fmt=marker,
            capsize=3,
            label=f"{stage} ({int(d.runs.max()) if d.runs.notna().any() else 0} seeds)",
            color="tab:gray" if stage == "screening" else "tab:blue",
        )
    ref = conf[conf.variant_name == REFERENCE]
    if len(ref):
        ax.axvline(ref.fraction.iloc[0], ls="--", color="tab:red", lw=1, label="original")
    ax.set_yticks(np.arange(len(names)), [labels[n] for n in names])
    ax.set(xlim=(-0.02, 1.02), xlabel="fraction of runs solved (final success >= 0.5), 95% CI")
    ax.set_title("Runs that escaped the decoy and solved the task")
    ax.legend(fontsize=8, loc="lower right")
    ax.grid(axis="x", alpha=0.3)
    return save_figure(fig, pathlib.Path(out_dir), "solved")


def _survival_plot(km: pd.DataFrame, labels: dict, out_dir) -> str:
    """Each variant's Kaplan-Meier curve of the fraction of runs that reached an evaluation
    with success >= 0.5, flat to the budget;
    ``original``, the reference, in a thick black line above the others."""
    fig, ax = new_figure(figsize=(8, 4.5))
    for i, (variant, d) in enumerate(km.groupby("variant", sort=True)):
        style = series_style(i)
        if variant == REFERENCE:
            style = {**style, "color": "black", "linestyle": "-"}
        ax.step(
            d.frames,
            1 - d.unsolved,
            where="post",
            label=labels.get(variant, variant),
            lw=2.6 if variant == REFERENCE else 1.4,
            zorder=3 if variant == REFERENCE else 2,
            **style,
        )
    ax.set(
        xlabel="frames",
        ylabel="fraction of runs that reached success >= 0.5 (Kaplan-Meier)",
        title="Frames to the first evaluation with success >= 0.5 (censored at the budget)",
        ylim=(-0.02, 1.02),
    )
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, pathlib.Path(out_dir), "survival")


def _signal_plot(signals: pd.DataFrame, labels: dict, out_dir) -> str | None:
    if not len(signals):
        return None
    d = signals.assign(label=signals.variant.map(lambda v: labels.get(v, v))).sort_values("label")
    places = [p for p in ("at_decoy", "at_goal", "elsewhere") if p in d and d[p].notna().any()]
    fig, ax = new_figure(figsize=(8, 0.45 * len(d) + 1.6))
    y = np.arange(len(d))
    width = 0.8 / max(len(places), 1)
    for i, place in enumerate(places):
        ax.barh(
            y + (i - (len(places) - 1) / 2) * width,
            d[place],
            height=width,
            label=place.replace("_", " "),
            color=series_style(i)["color"],
        )
    ax.set_yticks(y, d.label)
    ax.set(
        xlabel="mean signal over training (variance_bonus, after bonus_norm)",
        title="Where the signal is large: steps ending at the decoy, at the goal, elsewhere",
    )
    ax.legend(fontsize=8)
    return save_figure(fig, pathlib.Path(out_dir), "signal_places")


def study_report(records, out_dir, budget: int, title: str = "Study report") -> dict:
    """Write the study's tables, figures and report (module docstring); returns the tables."""
    out_dir = pathlib.Path(out_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        tables = study_tables(records, budget)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, table in tables.items():
        atomic_write_text(out_dir / f"{name}.csv", table.to_csv(index=False))
    conf = tables["confirmation_runs"]
    labels = conf.drop_duplicates("variant").set_index("variant").label.to_dict()
    solved = tables["solved"].assign(
        label=lambda d: d.variant_name.map(
            conf.drop_duplicates("variant_name").set_index("variant_name").label
        )
    )
    figures = [_solved_plot(solved, out_dir), _survival_plot(tables["survival"], labels, out_dir)]
    signal = _signal_plot(tables["signals"], labels, out_dir)
    _, curves = collect_runs(pathlib.Path(records) / "confirmation")
    curves = curves[curves.status == "complete"].assign(
        variant=lambda c: c.variant.map(lambda v: labels.get(v, v))
    )
    extra = []
    for value in ("cycle_success", "cycle_trapped"):
        extra += learning_curves(curves, out_dir, value)
    blocks = [
        ("h1", title),
        ("h2", "Answer"),
        ("list", answer(tables)),
        ("img", figures[0]),
        ("table", tables["headline"]),
        (
            "p",
            "Confirmation runs only (seeds that screening never saw). Solved: final evaluation "
            "success >= 0.5 over 32 episodes; trapped: final trapped rate >= 0.5. Solved - "
            "original: the difference in solved fraction with Newcombe's 95% interval, "
            "unadjusted for the other variants (exploratory, added after the plan). P(better): "
            "rliable's probability of improvement on final success.",
        ),
        ("h2", "How fast: frames to solve"),
        ("img", figures[1]),
        ("table", fmt_table(tables["logrank"])),
        (
            "p",
            "Reached: the runs with an evaluation of success >= 0.5 at some point (the event of "
            "the survival curves), which a run may reach and then lose; solved counts the final "
            "evaluation only.",
        ),
        ("h2", "What the signal did"),
        *([("img", signal)] if signal else []),
        ("list", signal_reading(tables, labels)),
        (
            "table",
            fmt_table(
                tables["signals"].assign(
                    variant=lambda d: d.variant.map(lambda v: labels.get(v, v))
                )
            ),
        ),
        (
            "table",
            fmt_table(
                tables["signal_scale"].assign(
                    variant=lambda d: d.variant.map(lambda v: labels.get(v, v))
                )
            ),
        ),
        ("h2", "Learning curves (confirmation)"),
        *[("img", f) for f in extra],
        ("h2", "Screening: the coefficient each variant was confirmed at"),
        ("table", fmt_table(tables["selection"])),
    ]
    if "sparse_outcomes" in tables:
        blocks += [
            ("h2", "Exploratory: the sparse decoy (delta_sparse never calibrated)"),
            ("table", fmt_table(tables["sparse_outcomes"].dropna(axis=1, how="all"))),
            ("table", fmt_table(tables["sparse_mcnemar"])),
        ]
    blocks += [
        ("h2", "Full tables"),
        (
            "details",
            (
                "Fisher's exact and chi-square tests (confirmation)",
                "outcomes.csv",
                tables["outcomes"].dropna(axis=1, how="all"),
            ),
        ),
        ("details", ("Paired exact McNemar tests", "mcnemar.csv", tables["mcnemar"])),
        (
            "details",
            (
                "Exploratory: solved fraction against original, and the fewest detectable",
                "differences.csv",
                tables["differences"],
            ),
        ),
        ("details", ("IQM of final success", "iqm.csv", tables["iqm"])),
        ("details", ("Probability of improvement", "improvement.csv", tables["improvement"])),
        ("details", ("Frames to solve per run", "frames_to_solve.csv", tables["frames_to_solve"])),
    ]
    write_report(blocks, out_dir, title)
    return tables
