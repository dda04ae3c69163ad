"""The variance signal over training and what it costs: is sigma_hat bounded, and how much
slower is a run with it than ``original``?"""

from __future__ import annotations

import pandas as pd

SIGNAL = "variance_bonus_mean"  # per cycle: mean sigma_hat the loss saw (RND: intrinsic reward)
#: per cycle, with bonus_norm: mean |sigma_hat| before and after the normalisation
MAGNITUDES = {
    "raw_abs_mean": "variance_bonus_raw_abs_mean",
    "normalised_abs_mean": "variance_bonus_abs_mean",
    "term_mean": "variance_term_mean",  # the term the advantage (or objective) gets
}
SIGNAL_COLUMNS = [
    "env",
    "variant",
    "runs",
    "signal_first",
    "signal_mid",
    "signal_last",
    "signal_max",
    "raw_abs_mean",
    "normalised_abs_mean",
    "term_mean",
    "wall_time",
    "wall_time_ratio",
]


def signal_table(curves: pd.DataFrame, done: pd.DataFrame, reference: str) -> pd.DataFrame:
    """Per env and variant: the mean over runs of ``variance_bonus_mean`` at the first cycle,
    the middle one (``(last + 1) // 2``: 30 of 0..59) and the last, and its largest value in
    any run; with ``bonus_norm``, the mean ``|sigma_hat|`` over every cycle of every run
    before the normalisation and after it (``raw_abs_mean``, ``normalised_abs_mean``: is there
    a signal to normalise?); the mean over every cycle of ``variance_term_mean`` (the term
    the loss adds: c3 x the signal or its division); the mean wall time per run and its ratio
    to ``reference``'s in the same env.

    Only complete runs count; variants without a signal get wall times only.
    """
    if not len(done):
        return pd.DataFrame(columns=SIGNAL_COLUMNS)
    complete = set(done.run_dir)
    curves = curves[curves.run_dir.isin(complete)] if len(curves) else curves
    rows = []
    for (env, variant), d in done.groupby(["env", "variant"], sort=True):
        row = {"env": env, "variant": variant, "runs": len(d), "wall_time": d.wall_time.mean()}
        reference_runs = done[(done.env == env) & (done.variant == reference)]
        row["wall_time_ratio"] = (
            row["wall_time"] / reference_runs.wall_time.mean()
            if len(reference_runs)
            else float("nan")
        )
        c = curves[(curves.env == env) & (curves.variant == variant)] if len(curves) else curves
        if len(c) and SIGNAL in c.columns and c[SIGNAL].notna().any():
            last = int(c.cycle.max())
            at = c.groupby("cycle")[SIGNAL].mean()
            row.update(
                signal_first=at.get(0, float("nan")),
                signal_mid=at.get((last + 1) // 2, float("nan")),
                signal_last=at.get(last, float("nan")),
                signal_max=c[SIGNAL].max(),
            )
        for column, metric in MAGNITUDES.items():
            if len(c) and metric in c.columns and c[metric].notna().any():
                row[column] = c[metric].mean()
        rows.append(row)
    return pd.DataFrame(rows).reindex(columns=SIGNAL_COLUMNS)
