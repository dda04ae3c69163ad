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


#: The panels of :func:`magnitude_curves`: name, the metric read, and the one read instead
#: where a variant's runs have no bonus_norm (RND normalises its own reward: its
#: ``variance_bonus_mean`` is the intrinsic reward the advantage gets, >= 0).
MAGNITUDE_PANELS = (
    ("before bonus_norm", "variance_bonus_raw_abs_mean", None),
    ("after bonus_norm", "variance_bonus_abs_mean", "variance_bonus_mean"),
    ("the term", "variance_term_mean", None),
)
MAGNITUDE_COLUMNS = ["env", "variant", "panel", "metric", "frames", "mean", "runs"]


def magnitude_curves(curves: pd.DataFrame, done: pd.DataFrame) -> pd.DataFrame:
    """The signal over training, per env, variant and panel of :data:`MAGNITUDE_PANELS`:
    at each frame count, the mean over complete runs of the signal's mean ``|sigma_hat|``
    before ``bonus_norm`` divided it, after it, and of the term the loss adds
    (``variance_term_mean``), with the number of runs averaged. A variant without
    ``bonus_norm`` but with a signal (``rnd``) gets its ``variance_bonus_mean`` in the
    "after" panel (``metric`` says which was read); variants without a metric get no rows."""
    if not len(done) or not len(curves):
        return pd.DataFrame(columns=MAGNITUDE_COLUMNS)
    curves = curves[curves.run_dir.isin(set(done.run_dir))]
    rows = []
    for (env, variant), c in curves.groupby(["env", "variant"], sort=True):
        for panel, metric, instead in MAGNITUDE_PANELS:
            read = metric if _has(c, metric) else None
            if read is None and instead and not _has(c, "variance_bonus_raw_abs_mean"):
                read = instead if _has(c, instead) else None
            if read is None:
                continue
            at = c[c[read].notna()].groupby("frames")[read]
            for frames, mean, runs in zip(at.mean().index, at.mean(), at.count(), strict=True):
                row = {"env": env, "variant": variant, "panel": panel, "metric": read}
                rows.append({**row, "frames": frames, "mean": mean, "runs": runs})
    return pd.DataFrame(rows, columns=MAGNITUDE_COLUMNS)


def _has(curves: pd.DataFrame, metric: str) -> bool:
    return metric in curves.columns and bool(curves[metric].notna().any())
