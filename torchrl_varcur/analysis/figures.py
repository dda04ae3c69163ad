"""Figures of a sweep (matplotlib, PNG + SVG): learning curves, IQM, performance profiles,
box plots (the thesis' Figure 6)."""

from __future__ import annotations

import pathlib

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.artist import setp
from matplotlib.figure import Figure
from scipy import stats as sps

#: Line styles after the 10 colours are used up: series i is colour i % 10, style i // 10.
LINE_STYLES = ("-", "--", ":", "-.")


def series_style(i: int) -> dict:
    """The i-th series' colour and line style: distinct for up to 40 series (13 variants
    outrun a 10-colour palette)."""
    return {
        "color": matplotlib.colormaps["tab10"](i % 10),
        "linestyle": LINE_STYLES[(i // 10) % len(LINE_STYLES)],
    }


#: File names longer than this (a setting's label can be long) are cut and given a hash.
MAX_NAME = 120


def file_name(name: str) -> str:
    """``name`` as a file name: unchanged up to :data:`MAX_NAME` characters, else its start
    and a short hash of the whole (distinct names stay distinct; file systems allow 255 bytes)."""
    import hashlib

    if len(name.encode()) <= MAX_NAME:
        return name
    digest = hashlib.sha1(name.encode()).hexdigest()[:10]
    return f"{name.encode()[: MAX_NAME - 11].decode(errors='ignore')}-{digest}"


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize, **kwargs):
    """A figure and its axes (``Figure.subplots``, which takes pyplot's ``subplots``
    arguments), made without pyplot: importing or drawing leaves the caller's backend (a
    notebook's) and pyplot's figures as they were."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kwargs)


def save_figure(fig, out_dir: pathlib.Path, name: str) -> str:
    """Write ``fig`` as ``<name>.png`` and ``<name>.svg`` in ``out_dir`` (long names cut,
    :func:`file_name`); returns the PNG's name."""
    name = file_name(name)
    for ext in ("png", "svg"):
        fig.savefig(out_dir / f"{name}.{ext}", dpi=100, bbox_inches="tight")
    return f"{name}.png"


#: The range a per-cycle outcome can take: its interval band is clipped to it (a rate's t
#: interval near 0 or 1 would otherwise reach below 0 or above 1; ``cube_moved`` is a
#: distance in metres, never below 0). ``None``: unbounded on that side.
VALUE_RANGES = {
    "cycle_success": (0.0, 1.0),
    "cycle_trapped": (0.0, 1.0),
    "touch_rate": (0.0, 1.0),
    "cube_moved": (0.0, None),
}


def learning_curves(curves: pd.DataFrame, out_dir, value: str = "cycle_reward") -> list[str]:
    """Per env: mean of ``value`` over seeds against frames, per variant, with its 95% t interval
    (``curves_<env>.png`` for the cycle reward, ``curves_<env>_<value>.png`` otherwise), the
    band clipped to the value's range (:data:`VALUE_RANGES`)."""
    low, high = VALUE_RANGES.get(value, (None, None))
    clipped = ""  # the y label says where the band is clipped
    if low is not None and high is not None:
        clipped = f", clipped to [{low:g}, {high:g}]"
    elif low is not None:
        clipped = f", clipped below at {low:g}"
    elif high is not None:
        clipped = f", clipped above at {high:g}"
    out_dir = pathlib.Path(out_dir)
    names = []
    if value not in curves:
        return names
    for env, d in curves[curves[value].notna()].groupby("env", sort=True):
        fig, ax = new_figure(figsize=(8, 4.5))
        for i, (variant, dv) in enumerate(d.groupby("variant", sort=True)):
            g = dv.groupby("frames")[value]
            mean, sem, n = g.mean(), g.sem(), g.count()
            half = sps.t.ppf(0.975, (n - 1).clip(lower=1)) * sem.fillna(0)
            label = f"{variant} ({int(n.max())})"
            line = ax.plot(mean.index, mean, label=label, lw=1.4, **series_style(i))[0]
            lower, upper = (mean - half).clip(low, high), (mean + half).clip(low, high)
            ax.fill_between(mean.index, lower, upper, color=line.get_color(), alpha=0.15, lw=0)
        ax.set(
            xlabel="frames",
            ylabel=f"{value} (mean, 95% CI over seeds{clipped})",
            title=f"{env}: learning curves",
        )
        # Beside the axes, so that it hides no curve (the saved figure's box takes it in).
        ax.legend(
            fontsize=7,
            title="variant (runs)",
            title_fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
        )
        suffix = "" if value == "cycle_reward" else f"_{value}"
        names.append(save_figure(fig, out_dir, f"curves_{env}{suffix}"))
    return names


def box_plots(runs: pd.DataFrame, out_dir, metrics=("best_reward", "best_iteration")) -> list[str]:
    """Per env: box plots of each metric per variant (the thesis' Figure 6), runs as dots."""
    out_dir = pathlib.Path(out_dir)
    names = []
    for env, d in runs.groupby("env", sort=True):
        variants = sorted(d.variant.unique())
        fig, axes = new_figure(1, len(metrics), figsize=(5 * len(metrics), 4.5), squeeze=False)
        for ax, metric in zip(axes[0], metrics, strict=True):
            data = [d[d.variant == v][metric].dropna().to_numpy() for v in variants]
            ax.boxplot(data, tick_labels=variants)
            for i, x in enumerate(data, start=1):
                ax.plot(
                    np.full(len(x), i) + np.linspace(-0.08, 0.08, len(x)),
                    x,
                    ".",
                    color="k",
                    alpha=0.5,
                )
            ax.set(title=f"{env}: {metric}", ylabel=metric)
            setp(ax.get_xticklabels(), rotation=45, ha="right")

        names.append(save_figure(fig, out_dir, f"boxes_{env}"))
    return names


def iqm_plot(iqm: pd.DataFrame, out_dir) -> list[str]:
    """Per env: IQM with 95% bootstrap CIs per variant, one panel per metric (``iqm_<env>.png``)."""
    out_dir = pathlib.Path(out_dir)
    names = []
    for env, e in iqm.groupby("env", sort=True):
        metrics = list(e.metric.unique())
        variants = sorted(e.variant.unique())
        fig, axes = new_figure(
            1,
            len(metrics),
            figsize=(4 * len(metrics) + 1.5, 0.4 * len(variants) + 1.5),
            squeeze=False,
            sharey=True,
        )
        for ax, metric in zip(axes[0], metrics, strict=True):
            d = e[e.metric == metric].set_index("variant").reindex(variants)
            y = np.arange(len(d))
            ax.errorbar(d.iqm, y, xerr=[d.iqm - d.ci_low, d.ci_high - d.iqm], fmt="o", capsize=3)
            ax.set(title=f"IQM of {metric} (95% CI)", xlabel=metric)
            ax.grid(axis="x", alpha=0.3)
        axes[0][0].set_yticks(np.arange(len(variants)), variants)
        fig.suptitle(env)
        fig.tight_layout()
        names.append(save_figure(fig, out_dir, f"iqm_{env}"))
    return names


def performance_profile_plot(profiles: pd.DataFrame, out_dir) -> list[str]:
    """Per env: rliable's performance profiles, the fraction of runs above each threshold with
    95% CI bands (``profiles_<env>.png``)."""
    out_dir = pathlib.Path(out_dir)
    names = []
    for env, e in profiles.groupby("env", sort=True) if len(profiles) else []:
        metric = e.metric.iloc[0]
        fig, ax = new_figure(figsize=(6.5, 4))
        for i, (variant, d) in enumerate(e.groupby("variant", sort=True)):
            d = d.sort_values("tau")
            style = series_style(i)
            line = ax.plot(
                d.tau, d.fraction, label=variant, lw=1.4, drawstyle="steps-post", **style
            )[0]
            ax.fill_between(
                d.tau, d.ci_low, d.ci_high, color=line.get_color(), alpha=0.15, lw=0, step="post"
            )
        ax.set(
            xlabel=f"{metric} threshold tau",
            ylabel=f"fraction of runs with {metric} > tau",
            title=f"{env}: performance profiles (95% CI)",
            ylim=(-0.02, 1.02),
        )
        ax.legend(fontsize=7, ncol=2)
        names.append(save_figure(fig, out_dir, f"profiles_{env}"))
    return names


#: The y axes of :func:`signal_magnitude_plot`, per panel of ``magnitude_curves``.
MAGNITUDE_LABELS = {
    "before bonus_norm": "mean |sigma_hat| before bonus_norm",
    "after bonus_norm": "mean |sigma_hat| after bonus_norm",
    "without bonus_norm": "mean sigma_hat, no bonus_norm\n(rnd: its intrinsic reward)",
    "the term": "mean term the loss adds\n(variance_term_mean)",
}


def symlog_threshold(largest: float, decades: int = 4) -> float:
    """The symmetric-log threshold ``10 ** floor(log10(largest) - decades)``: at least
    ``decades`` decades below ``largest`` and a power of ten, so that the ticks at +-it sit a
    full decade from 0 (a threshold between powers of ten puts the nearest ticks inside the
    linear range, where their labels overlap 0's); 1 where ``largest`` is 0."""
    return 10.0 ** np.floor(np.log10(largest) - decades) if largest > 0 else 1.0


def signal_magnitude_plot(magnitudes: pd.DataFrame, out_dir, variants=None) -> list[str]:
    """Per env: the signal over training, one panel per quantity of
    :func:`~torchrl_varcur.analysis.signals.magnitude_curves` (before ``bonus_norm``, after
    it, without it, the term), the mean over runs per variant against frames with the runs'
    interquartile band (``signal_magnitude_<env>.png``); a log axis, so that a signal near
    zero stays visible (where a panel has values <= 0, symmetric log down to a power of ten
    at least 4 decades below its largest magnitude, linear nearer 0: :func:`symlog_threshold`).
    ``variants`` (env -> variant names) gives each variant the style it has in
    :func:`learning_curves`, where the variants without a signal take theirs; default: the
    variants drawn. Nothing where no run has a signal."""
    out_dir = pathlib.Path(out_dir)
    names = []
    for env, e in magnitudes.groupby("env", sort=True):
        panels = [p for p in MAGNITUDE_LABELS if (e.panel == p).any()]
        everyone = sorted(set(e.variant) | set((variants or {}).get(env, ())))
        style = {v: series_style(i) for i, v in enumerate(everyone)}
        runs = e.groupby("variant").runs.max()
        fig, axes = new_figure(
            1, len(panels), figsize=(5.5 * len(panels), 4.5), squeeze=False, sharex=True
        )
        legend = {}
        for ax, panel in zip(axes[0], panels, strict=True):
            d = e[e.panel == panel]
            for variant, dv in d.groupby("variant", sort=True):
                label = f"{variant} ({int(runs[variant])})"
                (legend[label],) = ax.plot(
                    dv.frames, dv["mean"], label=label, lw=1.4, **style[variant]
                )
                ax.fill_between(
                    dv.frames, dv.q25, dv.q75, color=style[variant]["color"], alpha=0.12, lw=0
                )
            if (d[["mean", "q25", "q75"]] > 0).all(axis=None):
                ax.set_yscale("log")
            else:  # signed: logarithmic down to symlog_threshold (4-5 decades), then linear
                largest = np.abs(d[["mean", "q25", "q75"]].to_numpy()).max()
                ax.set_yscale("symlog", linthresh=symlog_threshold(largest))
            ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
            ax.set(xlabel="frames", ylabel=MAGNITUDE_LABELS[panel], title=panel)
        legend = dict(sorted(legend.items()))
        fig.legend(
            legend.values(),
            legend.keys(),
            loc="center left",
            bbox_to_anchor=(1.0, 0.5),
            fontsize=8,
            title="variant (runs)",
        )
        fig.suptitle(
            f"{env}: the signal over training (mean over runs, band: their interquartile range)"
        )
        fig.tight_layout()
        names.append(save_figure(fig, out_dir, f"signal_magnitude_{env}"))
    return names
