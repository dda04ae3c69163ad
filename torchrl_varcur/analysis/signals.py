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
        if _has(c, SIGNAL):
            last = int(c.cycle.max())
            at = c.groupby("cycle")[SIGNAL].mean()
            row.update(
                signal_first=at.get(0, float("nan")),
                signal_mid=at.get((last + 1) // 2, float("nan")),
                signal_last=at.get(last, float("nan")),
                signal_max=c[SIGNAL].max(),
            )
        for column, metric in MAGNITUDES.items():
            if _has(c, metric):
                row[column] = c[metric].mean()
        rows.append(row)
    return pd.DataFrame(rows).reindex(columns=SIGNAL_COLUMNS)


#: The panels of :func:`magnitude_curves`: name and the per-cycle metric it reads. A run
#: with ``bonus_norm`` logs the first two (mean ``|sigma_hat|`` before and after); one with
#: a signal and no ``bonus_norm`` (the thesis' form; ``rnd``, whose ``RNDTransform``
#: normalises its own reward) only the signal's mean, ``variance_bonus_mean``: the third
#: panel, read only where the first two are absent. Every signal logs the term it adds.
MAGNITUDE_PANELS = (
    ("before bonus_norm", "variance_bonus_raw_abs_mean"),
    ("after bonus_norm", "variance_bonus_abs_mean"),
    ("without bonus_norm", "variance_bonus_mean"),
    ("the term", "variance_term_mean"),
)
MAGNITUDE_COLUMNS = ["env", "variant", "panel", "metric", "frames", "mean", "q25", "q75", "runs"]


def magnitude_curves(curves: pd.DataFrame, done: pd.DataFrame) -> pd.DataFrame:
    """The signal over training, per env, variant and panel of :data:`MAGNITUDE_PANELS`: at
    each frame count, the mean over complete runs of the signal's mean ``|sigma_hat|``
    before ``bonus_norm`` divided it and after it (runs with ``bonus_norm``), of its mean
    ``variance_bonus_mean`` (runs with a signal and no ``bonus_norm``, e.g. ``rnd``'s
    intrinsic reward), and of the term the loss adds (``variance_term_mean``: c3 x the
    signal or its division), with the runs' quartiles and how many runs were averaged.
    Variants without the metric get no rows."""
    if not len(done) or not len(curves):
        return pd.DataFrame(columns=MAGNITUDE_COLUMNS)
    curves = curves[curves.run_dir.isin(set(done.run_dir))]
    rows = []
    for (env, variant), c in curves.groupby(["env", "variant"], sort=True):
        normalised = _has(c, "variance_bonus_raw_abs_mean") or _has(c, "variance_bonus_abs_mean")
        for panel, metric in MAGNITUDE_PANELS:
            if not _has(c, metric) or (panel == "without bonus_norm" and normalised):
                continue
            at = c[c[metric].notna()].groupby("frames")[metric]
            stats = pd.DataFrame(
                {"mean": at.mean(), "q25": at.quantile(0.25), "q75": at.quantile(0.75)}
            )
            key = {"env": env, "variant": variant, "panel": panel, "metric": metric}
            rows.append(stats.assign(runs=at.count(), **key).reset_index())
    if not rows:
        return pd.DataFrame(columns=MAGNITUDE_COLUMNS)
    return pd.concat(rows, ignore_index=True)[MAGNITUDE_COLUMNS]


def _has(curves: pd.DataFrame, metric: str) -> bool:
    return metric in curves.columns and bool(curves[metric].notna().any())
