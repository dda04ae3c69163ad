"""Sweep statistics against independent computations, and sweeps through Hydra's launchers."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from tests.test_trainer import same_summary
from torchrl_varcur.analysis import (
    analyze,
    collect_runs,
    figures,
    games_howell,
    iqm,
    one_way_anova,
    probability_of_improvement,
    table1,
    tukey_hsd,
    welch_anova,
)

from . import scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]


def synthetic(
    effect: float, n: int = 8, seed: int = 0, variants=("original", "tv", "evad")
) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for i, v in enumerate(variants):
        for s in range(n):
            rows.append(
                {
                    "env": "E",
                    "variant": v,
                    "seed": s,
                    "best_iteration": 20 + effect * i + rng.normal(0, 2),
                    "best_reward": -5 + rng.normal(0, 1 + i),
                }
            )
    return pd.DataFrame(rows)


@pytest.mark.parametrize("effect", [0.0, 5.0])
def test_anova_matches_scipy_and_has_one_observation_per_run(effect):
    data = synthetic(effect)
    res = one_way_anova(data, "best_iteration")
    ref = sps.f_oneway(*[d.best_iteration for _, d in data.groupby("variant")])
    assert res["F"] == pytest.approx(ref.statistic, rel=1e-10)
    assert res["p"] == pytest.approx(ref.pvalue, rel=1e-8)
    assert (res["df_between"], res["df_within"]) == (2, len(data) - 3)
    assert (res["p"] < 0.05) == (effect > 0)


def test_tukey_and_table1_against_hand_computed_means():
    data = synthetic(5.0)
    tk = tukey_hsd(data, "best_iteration")
    means = data.groupby("variant").best_iteration.mean()
    assert len(tk) == 3
    for row in tk.itertuples():
        assert row.meandiff == pytest.approx(means[row.group2] - means[row.group1], abs=1e-3)
        assert row.reject == (row.p_adj < 0.05)
        assert row.lower < row.meandiff < row.upper
    t1 = table1(data, tk)
    assert set(t1.variant) == {"tv", "evad"}
    for row in t1.itertuples():
        assert row.meandiff == pytest.approx(means[row.variant] - means["original"])
    assert t1.set_index("variant").loc["evad", "significant"]


def test_welch_and_games_howell_reduce_to_welch_t_test_for_two_groups():
    data = synthetic(3.0, variants=("original", "tv"))
    x, y = (d.best_reward.to_numpy() for _, d in data.groupby("variant"))
    t = sps.ttest_ind(y, x, equal_var=False)
    w = welch_anova(data, "best_reward")
    assert w["F"] == pytest.approx(t.statistic**2, rel=1e-8)
    assert w["p"] == pytest.approx(t.pvalue, rel=1e-6)
    gh = games_howell(data, "best_reward")
    assert gh.p_adj.iloc[0] == pytest.approx(t.pvalue, rel=1e-4)
    assert gh.meandiff.iloc[0] == pytest.approx(y.mean() - x.mean())
    # With two groups the Games-Howell interval is Welch's t interval.
    ci = t.confidence_interval(0.95)
    assert (gh.lower.iloc[0], gh.upper.iloc[0]) == pytest.approx((ci.low, ci.high), rel=1e-6)


def test_signal_table_hand_computed():
    from torchrl_varcur.analysis.signals import signal_table

    done = pd.DataFrame(
        {
            "run_dir": ["a", "b", "c", "d"],
            "env": ["E"] * 4,
            "variant": ["original", "original", "ev", "ev"],
            "wall_time": [10.0, 14.0, 30.0, 36.0],
        }
    )
    rows = []
    for run, offset in (("c", 0.0), ("d", 2.0)):
        for cycle in range(5):  # 0..4: the middle cycle is (4 + 1) // 2 = 2
            rows.append(
                {
                    "run_dir": run,
                    "env": "E",
                    "variant": "ev",
                    "cycle": cycle,
                    "variance_bonus_mean": cycle * 10 + offset,
                    "variance_bonus_raw_abs_mean": 100.0 + cycle + offset,  # bonus_norm's
                    "variance_bonus_abs_mean": 1.0 + offset,
                    "variance_term_mean": 0.5,
                }
            )
    rows.append(
        {"run_dir": "x", "env": "E", "variant": "ev", "cycle": 4, "variance_bonus_mean": 1e9}
    )  # an incomplete run: not counted
    table = signal_table(pd.DataFrame(rows), done, "original").set_index("variant")
    assert table.loc["ev", "signal_first"] == 1.0
    assert table.loc["ev", "signal_mid"] == 21.0
    assert table.loc["ev", "signal_last"] == 41.0
    assert table.loc["ev", "signal_max"] == 42.0
    assert table.loc["ev", "wall_time_ratio"] == pytest.approx(33.0 / 12.0)
    assert table.loc["original", "wall_time_ratio"] == 1.0
    assert np.isnan(table.loc["original", "signal_first"])
    assert table.loc["ev", "raw_abs_mean"] == 103.0  # (100..104 and 102..106) / 10
    assert table.loc["ev", "normalised_abs_mean"] == 2.0
    assert table.loc["ev", "term_mean"] == 0.5
    assert np.isnan(table.loc["original", "raw_abs_mean"])


@pytest.mark.parametrize(
    "largest, threshold", [(0.5, 1e-5), (1.0, 1e-4), (3e-2, 1e-6), (999.0, 1e-2), (0.0, 1.0)]
)
def test_symlog_threshold_is_a_power_of_ten_four_decades_down(largest, threshold):
    assert figures.symlog_threshold(largest) == pytest.approx(threshold, rel=1e-12)


def test_symlog_ticks_nearest_zero_sit_a_decade_from_it():
    """The ticks at +-threshold are at least as far from 0 as threshold is from 10 x threshold,
    so their labels cannot overlap 0's (a threshold of 5e-5 put 1e-5 a fifth of a decade off)."""
    fig, ax = figures.new_figure(figsize=(6.4, 4.8))
    ax.plot([0, 1, 2], [-0.5, 0.0, 0.5])
    ax.set_yscale("symlog", linthresh=figures.symlog_threshold(0.5))
    fig.draw_without_rendering()
    ticks = sorted(t for t in ax.get_yticks() if -0.5 <= t <= 0.5)
    nearest = ticks.index(0.0)  # the ticks beside 0, and the next one up
    np.testing.assert_allclose(ticks[nearest - 1 : nearest + 3], [-1e-5, 0.0, 1e-5, 1e-4])
    y = ax.transData.transform([(0, v) for v in ticks[nearest - 1 : nearest + 3]])[:, 1]
    decade = y[3] - y[2]  # matplotlib gives each linear half a decade's height / (1 - 1/10)
    assert y[1] - y[0] == pytest.approx(y[2] - y[1]) == pytest.approx(decade / 0.9)


def test_signal_magnitude_curves_and_figure_hand_computed(tmp_path, monkeypatch):
    from torchrl_varcur.analysis.signals import magnitude_curves

    done = pd.DataFrame({"run_dir": ["a", "b", "e", "c", "t", "d"], "env": "E"})
    rows = []
    for run, offset in (("a", 0.0), ("b", 2e-6), ("e", 4e-6)):  # tvad with bonus_norm
        for frames in (100, 200):
            rows.append(
                {
                    "run_dir": run,
                    "env": "E",
                    "variant": "tvad",
                    "frames": frames,
                    "variance_bonus_raw_abs_mean": frames * 1e-8 + offset,
                    "variance_bonus_abs_mean": 1.0 + offset * 1e6,
                    "variance_bonus_mean": 99.0,  # not read: the run has bonus_norm
                    "variance_term_mean": -0.5 if frames == 100 else 0.25,
                }
            )
    for frames, r_int in ((100, 0.5), (200, 0.25)):
        signal = {"variance_bonus_mean": r_int, "variance_term_mean": r_int}
        rows.append({"run_dir": "c", "env": "E", "variant": "rnd", "frames": frames, **signal})
        # tv in the thesis' form (no bonus_norm): only its mean signal and term
        signal = {"variance_bonus_mean": 3 * r_int, "variance_term_mean": 0.0}
        rows.append({"run_dir": "t", "env": "E", "variant": "tv", "frames": frames, **signal})
        rows.append({"run_dir": "d", "env": "E", "variant": "original", "frames": frames})
    rows.append(
        {
            "run_dir": "x",
            "env": "E",
            "variant": "tvad",
            "frames": 100,
            "variance_bonus_raw_abs_mean": 1e9,
        }
    )  # an incomplete run: not counted
    table = magnitude_curves(pd.DataFrame(rows), done)
    got = table.set_index(["variant", "panel", "frames"]).sort_index()
    before = got.loc[("tvad", "before bonus_norm")]
    np.testing.assert_allclose(before["mean"], [3e-6, 4e-6])  # (1, 3, 5) and (2, 4, 6) x 1e-6
    np.testing.assert_allclose(before.q25, [2e-6, 3e-6])  # numpy's linear quartiles of 3 runs
    np.testing.assert_allclose(before.q75, [4e-6, 5e-6])
    assert got.loc[("tvad", "after bonus_norm", 200), "mean"] == pytest.approx(3.0)
    assert got.loc[("tvad", "the term", 100), "mean"] == -0.5
    assert (got.loc["tvad"].runs == 3).all()
    assert "without bonus_norm" not in set(got.loc["tvad"].index.get_level_values(0))
    for variant, scale in (("rnd", 1), ("tv", 3)):
        d = table[table.variant == variant]
        assert set(d.panel) == {"without bonus_norm", "the term"}
        assert d[d.panel == "without bonus_norm"]["mean"].tolist() == [0.5 * scale, 0.25 * scale]
    assert "original" not in set(table.variant)

    drawn = []

    def keep(fig, out_dir, name):
        drawn.append((fig, name))
        return f"{name}.png"

    monkeypatch.setattr(figures, "save_figure", keep)
    everyone = {"E": ["original", "rnd", "tv", "tvad"]}  # learning_curves' styles: sorted
    assert figures.signal_magnitude_plot(table, tmp_path, everyone) == ["signal_magnitude_E.png"]
    fig = drawn[0][0]
    panels = ["before bonus_norm", "after bonus_norm", "without bonus_norm", "the term"]
    assert [ax.get_title() for ax in fig.axes] == panels
    assert [ax.get_yscale() for ax in fig.axes] == ["log", "log", "log", "symlog"]
    # |-0.5| x 1e-4 = 5e-5, rounded down to a power of ten
    assert fig.axes[3].yaxis.get_transform().linthresh == pytest.approx(1e-5)
    for ax, panel in zip(fig.axes, panels, strict=True):
        lines = ax.get_lines()
        assert sorted(line.get_label().split(" ")[0] for line in lines) == sorted(
            set(got.xs(panel, level="panel").index.get_level_values("variant"))
        )
        for line in lines:
            variant = line.get_label().split(" ")[0]
            expected = got.loc[(variant, panel)]
            np.testing.assert_allclose(line.get_xdata(), expected.index)
            np.testing.assert_allclose(line.get_ydata(), expected["mean"])
            assert line.get_color() == figures.series_style(everyone["E"].index(variant))["color"]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["rnd (1)", "tv (1)", "tvad (3)"]  # one legend, each variant once
    # a panel of zeros only: symmetric log, linear up to 1
    zeros = table.assign(mean=0.0, q25=0.0, q75=0.0)
    figures.signal_magnitude_plot(zeros[zeros.panel == "the term"], tmp_path)
    assert drawn[-1][0].axes[0].get_yscale() == "symlog"
    assert drawn[-1][0].axes[0].yaxis.get_transform().linthresh == 1.0
    assert figures.signal_magnitude_plot(table.iloc[:0], tmp_path) == []
    # through the real writer: PNG and SVG
    monkeypatch.undo()
    figures.signal_magnitude_plot(table, tmp_path)
    assert (tmp_path / "signal_magnitude_E.png").stat().st_size > 0
    assert (tmp_path / "signal_magnitude_E.svg").is_file()


def _fisher_two_sided(a, b, c, d):
    """Fisher's exact test by hand: the hypergeometric tables as likely as or less than this one."""
    from math import comb

    n1, n2, k = a + b, c + d, a + c
    p = lambda x: comb(n1, x) * comb(n2, k - x) / comb(n1 + n2, k)  # noqa: E731
    observed = p(a)
    return sum(p(x) for x in range(max(0, k - n2), min(k, n1) + 1) if p(x) <= observed * (1 + 1e-7))


def test_outcome_table_against_hand_computed_fisher_and_chi_square():
    from torchrl_varcur.analysis.outcomes import outcome_table

    success = {
        "original": [0, 0, 0.2, 0, 0.9, 0, 0, 0, 0, 0.1],
        "tv": [1, 0.8, 0.6, 1, 0, 1, 0.4, 1, 0.9, 1],
        "ev": [0, 1, 0, 0, 0.7, 0, 0, 0, 0, 0],
    }
    rows = []
    for variant, values in success.items():
        for seed, s in enumerate(values):
            rows.append(
                {
                    "env": "D",
                    "variant": variant,
                    "seed": seed,
                    "final_eval_success": s,
                    "final_eval_trapped": 1.0 - s if s < 0.5 else 0.0,
                }
            )
    table = outcome_table(pd.DataFrame(rows)).set_index("variant")
    assert table.loc["tv", "solved"] == 8 and table.loc["original", "solved"] == 1
    assert table.loc["original", "trapped"] == 9
    # tv: 8 of 10 against original's 1 of 10.
    assert table.loc["tv", "fisher_p"] == pytest.approx(_fisher_two_sided(8, 2, 1, 9), rel=1e-9)
    assert table.loc["ev", "fisher_p"] == pytest.approx(_fisher_two_sided(2, 8, 1, 9), rel=1e-9)
    assert np.isnan(table.loc["original", "fisher_p"])
    # Holm over the two tests: the smaller p doubled, the larger max(own, that).
    p_tv, p_ev = table.loc["tv", "fisher_p"], table.loc["ev", "fisher_p"]
    assert table.loc["tv", "fisher_p_holm"] == pytest.approx(min(1, 2 * p_tv))
    assert table.loc["ev", "fisher_p_holm"] == pytest.approx(max(min(1, 2 * p_tv), min(1, p_ev)))
    chi2 = sps.chi2_contingency([[1, 9], [2, 8], [8, 2]], correction=False).pvalue
    assert table.loc["tv", "chi2_p"] == pytest.approx(chi2, rel=1e-9)
    # Trapped (final trapped rate >= 0.5): original 9, tv 2, ev 8 of 10; the same tests.
    assert list(table.loc[["original", "tv", "ev"], "trapped"]) == [9, 2, 8]
    q_tv = table.loc["tv", "trapped_fisher_p"]
    assert q_tv == pytest.approx(_fisher_two_sided(2, 8, 9, 1), rel=1e-9)
    assert table.loc["tv", "trapped_fisher_p_holm"] == pytest.approx(min(1, 2 * q_tv))
    trapped_chi2 = sps.chi2_contingency([[8, 2], [9, 1], [2, 8]], correction=False).pvalue
    assert table.loc["ev", "trapped_chi2_p"] == pytest.approx(trapped_chi2, rel=1e-9)
    assert np.isnan(table.loc["tv", "touch_rate"])  # no Push outcomes on this task


def test_runs_on_a_changed_task_are_filed_apart():
    from torchrl_varcur.trainers.schema import env_label

    default = {"name": "PandaReachDecoyDense", "delta": 0.05, "decoy_distance": [0.08, 0.12]}
    assert env_label("PandaReachDecoyDense", default) == "PandaReachDecoyDense"
    changed = {**default, "delta": 0.03, "min_angle": 135.0}
    assert env_label("PandaReachDecoyDense", changed) == "PandaReachDecoyDense[delta=0.03]"
    assert env_label("PandaReachDense", {"name": "PandaReachDense", "num_threads": 2}) == (
        "PandaReachDense"
    )


def test_robust_aggregates_hand_computed():
    assert iqm(np.arange(1, 9)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert probability_of_improvement([3, 2], [1, 2]) == pytest.approx((1 + 1 + 1 + 0.5) / 4)


def _sweep(tmp_path, launcher_args, overrides):
    small = [
        "cycles=2",
        "num_envs=4",
        "ppo.frames_per_cycle=256",
        "ppo.minibatch_size=128",
        "ppo.epochs=1",
        "eval_every=2",
        "eval_episodes=4",
        "progress=false",
        "logger=none",
    ]
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "train.py"),
        "-m",
        *overrides,
        *small,
        f"hydra.sweep.dir={tmp_path}",
        *launcher_args,
    ]
    return scripts.run(cmd, capture_output=True, text=True, cwd=tmp_path)


@pytest.mark.parametrize(
    "launcher",
    [
        ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
        ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10"],
    ],
    ids=["joblib", "submitit_local"],
)
def test_sweep_through_a_launcher_produces_a_complete_report(launcher, tmp_path):
    out = _sweep(tmp_path, launcher, ["variant=original,tv", "seed=0,1"])
    assert out.returncode == 0, out.stderr[-3000:]
    tables = analyze(tmp_path, bootstrap_reps=50)
    runs = tables["runs"]
    assert sorted(runs.status) == ["complete"] * 4
    assert sorted(zip(runs.variant, runs.seed, strict=True)) == [
        ("original", 0),
        ("original", 1),
        ("tv", 0),
        ("tv", 1),
    ]
    anova = tables["anova"]
    assert (anova.df_within == 4 - 2).all()  # one observation per run
    for name in (
        "runs.csv",
        "anova.csv",
        "tukey.csv",
        "table1.csv",
        "report.md",
        "report.html",
        "summary.csv",
        "profiles.csv",
        "boxes_PandaReachDense.png",
        "curves_PandaReachDense.png",
        "iqm_PandaReachDense.png",
        "profiles_PandaReachDense.png",
        "signal_magnitude_PandaReachDense.png",  # tv's signal, the real runs' metrics
        "signal_curves.csv",
    ):
        assert (tmp_path / "analysis" / name).is_file(), name
    # tv ran without bonus_norm: its signal is the mean variance_bonus_mean of its runs
    signal = tables["signal_curves"].query("variant == 'tv' and panel == 'without bonus_norm'")
    tv_curves = collect_runs(tmp_path)[1].query("variant == 'tv'")
    expected = tv_curves.groupby("frames").variance_bonus_mean.mean()
    np.testing.assert_allclose(signal.set_index("frames")["mean"], expected.loc[signal.frames])
    assert (signal.runs == 2).all()
    # The answer first: headline figures and the summary table before the folded full tables.
    page = (tmp_path / "analysis" / "report.html").read_text()
    assert page.index("curves_PandaReachDense.png") < page.index("<details>")
    assert page.index("IQM [95% CI]") < page.index("<details>")
    assert "`" not in page and "<code>" in page
    summary = tables["summary"]
    assert set(summary.metric) == {"best_reward", "best_iteration", "final_eval_success"}
    tv = summary[(summary.variant == "tv") & (summary.metric == "best_reward")].iloc[0]
    done = tables["runs"]
    means = done.groupby("variant").best_reward.mean()
    assert tv["diff_vs_original"] == pytest.approx(means["tv"] - means["original"])
    # The exported records (what a study commits) collect exactly like the sweep.
    from torchrl_varcur.analysis.collect import export_records

    sweep_runs, sweep_curves = collect_runs(tmp_path)
    export = tmp_path.parent / f"{tmp_path.name}_export"
    assert export_records(tmp_path, export) == 4
    assert not list(export.rglob("*.pt")) and (export / "multirun.yaml").is_file()
    exported_runs, exported_curves = collect_runs(export)
    pd.testing.assert_frame_equal(exported_runs, sweep_runs)
    pd.testing.assert_frame_equal(exported_curves, sweep_curves)
    with pytest.raises(FileExistsError):
        export_records(tmp_path, export)


def test_failing_job_does_not_spoil_the_sweep_and_rerun_skips_complete_runs(tmp_path):
    out = _sweep(tmp_path, [], ["variant=original", "seed=0,-1"])
    assert out.returncode != 0  # Hydra reports the failure at the end ...
    runs, _ = collect_runs(tmp_path)
    status = dict(zip(runs.seed, runs.status, strict=True))
    assert status == {0: "complete", -1: "failed"}  # ... after running every job
    failed_dir = tmp_path / runs[runs.status == "failed"].run_dir.iloc[0]
    assert "seed must be an integer >= 0" in (failed_dir / "error.txt").read_text()
    report = analyze(tmp_path, bootstrap_reps=20)
    assert "failed" in (tmp_path / "analysis" / "report.md").read_text()
    assert list(report["runs"].status).count("failed") == 1
    done_dir = tmp_path / runs[runs.status == "complete"].run_dir.iloc[0]
    before = json.loads((done_dir / "summary.json").read_text())
    mtime = (done_dir / "summary.json").stat().st_mtime_ns
    _sweep(tmp_path, [], ["variant=original", "seed=0,-1"])  # the same sweep again
    assert (done_dir / "summary.json").stat().st_mtime_ns == mtime
    assert json.loads((done_dir / "summary.json").read_text()) == before
    # A half-finished job (checkpoint, no summary) resumes from its checkpoint, not from scratch.
    metrics = (done_dir / "metrics.csv").read_text()
    (done_dir / "summary.json").unlink()
    _sweep(tmp_path, [], ["variant=original", "seed=0,-1"])
    resumed = json.loads((done_dir / "summary.json").read_text())
    same_summary(resumed, before)
    assert (done_dir / "metrics.csv").read_text() == metrics


def _job_without_a_run(sweep, task: list[str], job: dict) -> pathlib.Path:
    """A sweep asking for ``task`` (``variant=original,tv`` and ``job``'s values), in which
    only the ``original`` job started, and wrote Hydra's files but no run record."""
    overrides = [f"{k}={v}" for k, v in job.items()]
    (sweep / "multirun.yaml").write_text(
        f"hydra:\n  overrides:\n    task: {task + overrides}\n  launcher: {{}}\n"
        "ppo: {name: fast}\ncycles: 2\nnum_envs: 4\n"
    )
    job_dir = sweep / ",".join(sorted([*overrides, "variant=original"]))
    (job_dir / ".hydra").mkdir(parents=True)
    (job_dir / ".hydra" / "overrides.yaml").write_text(
        "".join(f"- {o}\n" for o in ["variant=original", *overrides])
    )
    (job_dir / ".hydra" / "config.yaml").write_text(
        "variant: {name: original}\nform: {name: effective}\nenv: {name: PandaReachDense}\n"
        + "".join(f"{k}: {v}\n" for k, v in job.items())
    )
    return job_dir


def test_missing_and_incomplete_runs_are_listed(tmp_path):
    _job_without_a_run(tmp_path, ["variant=original,tv"], {"seed": 0})
    runs, _ = collect_runs(tmp_path)
    assert dict(zip(runs.variant, runs.status, strict=True)) == {
        "original": "incomplete",
        "tv": "missing",
    }


def test_a_pack_job_without_runs_is_listed_as_its_seeds(tmp_path):
    # A pack (seeds=3) refused before any seed wrote a record, and a pack never started.
    job = _job_without_a_run(tmp_path, ["variant=original,tv"], {"seed": 4, "seeds": 3})
    (job / "error.txt").write_text("ConfigError: refused\n")
    runs, _ = collect_runs(tmp_path)
    got = sorted(zip(runs.variant, runs.seed.astype(int), runs.status, strict=True))
    assert got == [("original", s, "failed") for s in (4, 5, 6)] + [
        ("tv", s, "missing") for s in (4, 5, 6)
    ]


def test_pseudo_replication_is_the_thesis_df_and_overstates_significance():
    from torchrl_varcur.analysis.stats import pseudo_replicated

    # Two variants, no effect: each run has its own level (seed luck), cycles add small noise.
    rng = np.random.default_rng(5)
    curves, done = [], []
    for variant in ("original", "tv"):
        for seed in range(3):
            run = f"{variant}/{seed}"
            done.append({"run_dir": run, "env": "E", "variant": variant, "seed": seed})
            level = rng.normal(0, 1)
            for cycle in range(50):
                value = level + rng.normal(0, 0.1)
                curves.append(
                    {
                        "run_dir": run,
                        "env": "E",
                        "variant": variant,
                        "cycle": cycle,
                        "cycle_reward": value,
                    }
                )
    curves, done = pd.DataFrame(curves), pd.DataFrame(done)
    tables = pseudo_replicated(curves, done)
    a = tables["anova_pseudo"].iloc[0]
    assert (a.df_between, a.df_within) == (1, 2 * 3 * 50 - 2)  # every cycle an observation
    ref = sps.f_oneway(*[d.cycle_reward for _, d in curves.groupby("variant")])
    assert a.F == pytest.approx(ref.statistic, rel=1e-10)
    per_run = curves.groupby(["variant", "run_dir"]).cycle_reward.mean().reset_index()
    honest = one_way_anova(per_run, "cycle_reward")
    assert honest["df_within"] == 6 - 2
    # The same data: no effect by the honest test, "significant" by the thesis' method.
    assert honest["p"] > 0.05 and a.p < 1e-6
    t1 = tables["table1_pseudo"].set_index("variant")
    means = curves.groupby("variant").cycle_reward.mean()
    assert t1.loc["tv", "meandiff"] == pytest.approx(means["tv"] - means["original"])


def test_three_way_table1_puts_the_thesis_beside_both_analyses():
    from torchrl_varcur.analysis import three_way_table1
    from torchrl_varcur.analysis.thesis import THESIS_TABLE1

    per_run = pd.DataFrame(
        {
            "env": ["PandaReachDense"] * 2,
            "variant": ["tvad", "original_entropy"],
            "meandiff": [-1.0, 4.0],
            "p_adj": [0.8, 0.01],
            "significant": [False, True],
        }
    )
    pseudo = per_run.assign(meandiff=[-0.2, 0.3], p_adj=[1e-9, 0.5], significant=[True, False])
    out = three_way_table1(per_run, pseudo).set_index("variant")
    # Reach only (ours has no Push): the thesis' 6 models plus the model only ours has
    assert set(out.env) == {"PandaReachDense"}
    assert set(out.index) == set(THESIS_TABLE1[THESIS_TABLE1.env == "PandaReachDense"].variant) | {
        "original_entropy"
    }
    tvad = out.loc["tvad"]
    assert (tvad.thesis_meandiff, tvad.thesis_significant) == (-9.3, True)  # the thesis' print
    # The thesis' Table 1, transcribed again here ("*": not significant)
    printed = {
        "PandaReachDense": "absolute -3.5*, noise 2.1*, tvad -9.3, tv -2.6*, evad -8.3, ev -1.7*",
        "PandaPushDense": "absolute -89.6, noise -29.0, tvad -35.9, tv -70.5, evad -131.3, "
        "ev -98.5",
    }
    for env, text in printed.items():
        for item in text.split(", "):
            variant, value = item.split()
            row = THESIS_TABLE1[(THESIS_TABLE1.env == env) & (THESIS_TABLE1.variant == variant)]
            assert len(row) == 1 and row.meandiff.item() == float(value.rstrip("*"))
            assert row.significant.item() == (not value.endswith("*"))
    assert len(THESIS_TABLE1) == 12
    assert (tvad.per_run_meandiff, tvad.per_run_p_adj) == (-1.0, 0.8)
    assert (tvad.pseudo_meandiff, tvad.pseudo_p_adj) == (-0.2, 1e-9)
    assert np.isnan(out.loc["original_entropy", "thesis_meandiff"])
    assert np.isnan(out.loc["ev", "per_run_meandiff"]) and out.loc["ev", "thesis_meandiff"] == -1.7


def test_same_seed_control_finds_the_one_number_that_differs():
    from torchrl_varcur.analysis import same_seed_control

    curves, done = [], []
    for variant, seed, shift in [
        ("original", 0, 0.0),
        ("original", 1, 0.0),
        ("tv", 0, 0.0),  # equal to original on seed 0, NaN evaluations included
        ("tv", 1, 0.0),
        ("evad", 0, 0.5),  # one cycle's reward 0.5 off
        ("evad", 2, 0.0),  # original never ran seed 2: listed, nothing to compare
        ("noise", 0, "nan"),  # an evaluation NaN on its side only
        ("noise", 1, "short"),  # a cycle fewer
        ("absolute", 0, "best"),  # only its best_iteration differs
    ]:
        run = f"{variant}/{seed}"
        rewards = [-(seed + 1.0) * c for c in range(4)]
        if isinstance(shift, float):
            rewards[3] += shift
        for cycle, r in enumerate(rewards[:3] if shift == "short" else rewards):
            evaluation = np.nan if cycle < 3 else r
            curves.append(
                {
                    "run_dir": run,
                    "env": "E",
                    "variant": variant,
                    "seed": seed,
                    "cycle": cycle,
                    "cycle_reward": r,
                    "eval_return": r if shift == "nan" and cycle == 1 else evaluation,
                }
            )
        best = int(np.argmax(rewards)) + (1 if shift == "best" else 0)
        done.append(
            {
                "run_dir": run,
                "env": "E",
                "variant": variant,
                "seed": seed,
                "best_iteration": best,
                "best_reward": max(rewards),
            }
        )
    out = same_seed_control(pd.DataFrame(curves), pd.DataFrame(done))
    got = {(r.variant, r.seed): r for r in out.itertuples()}
    assert (got["tv", 0].max_abs_diff, got["tv", 0].identical) == (0.0, True)
    assert (got["tv", 1].max_abs_diff, got["tv", 1].identical) == (0.0, True)
    assert (got["evad", 0].max_abs_diff, got["evad", 0].identical) == (0.5, False)
    assert got["evad", 2].identical is None  # original never ran seed 2
    assert got["evad", 1].identical is None  # original's seed 1, which evad never ran
    assert got["noise", 0].max_abs_diff == np.inf and not got["noise", 0].identical
    assert got["noise", 1].max_abs_diff == np.inf and not got["noise", 1].identical
    absolute = got["absolute", 0]
    assert absolute.max_abs_diff == 0.0 and absolute.best_iteration_diff == 1.0
    assert absolute.identical is False


def test_as_run_models_behave_as_original_on_its_seeds_through_the_report(tmp_path):
    # The thesis' form: the variance term never reaches the gradient, so tv and evad on
    # original's seeds are original, number for number (the Table 1 study's control).
    out = _sweep(tmp_path, [], ["form=thesis_as_run", "variant=original,tv,evad", "seed=0,1"])
    assert out.returncode == 0, out.stderr[-3000:]
    tables = analyze(tmp_path, bootstrap_reps=20, pseudo_replicated=True)
    same = tables["same_seed"]
    assert len(same) == 4 and same.identical.all(), same
    three = tables["table1_three_way"].set_index("variant")
    assert three.loc["tv", "per_run_meandiff"] == 0.0 and three.loc["tv", "pseudo_meandiff"] == 0.0
    assert three.loc["tv", "thesis_meandiff"] == -2.6  # the thesis' row beside ours
    report = (tmp_path / "analysis" / "report.md").read_text()
    assert "The thesis' Table 1 beside ours" in report and "4 of 4 runs equal" in report


def test_anova_without_spread_within_groups_is_undefined_or_infinite_not_rounding_noise():
    same = pd.DataFrame({"variant": list("aabbcc"), "best_iteration": [59.0] * 6})
    res = one_way_anova(same, "best_iteration")
    assert np.isnan(res["F"]) and np.isnan(res["p"]) and res["df_within"] == 3
    apart = same.assign(best_iteration=[1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    res = one_way_anova(apart, "best_iteration")
    assert res["F"] == np.inf and res["p"] == 0.0


def test_thesis_pseudo_replication_counts_each_runs_best_iteration_once_per_cycle():
    from torchrl_varcur.analysis.thesis import thesis_pseudo_replicated

    # 3 models x 4 runs x 60 cycles, no effect: each run's best_iteration is seed luck
    rng = np.random.default_rng(2)
    done, curves = [], []
    for variant in ("original", "tv", "evad"):
        for seed in range(4):
            run = f"{variant}/{seed}"
            done.append(
                {
                    "run_dir": run,
                    "env": "E",
                    "variant": variant,
                    "seed": seed,
                    "best_iteration": float(rng.integers(20, 60)),
                    "best_reward": float(rng.normal()),
                }
            )
            curves += [
                {"run_dir": run, "env": "E", "variant": variant, "cycle": c} for c in range(60)
            ]
    done, curves = pd.DataFrame(done), pd.DataFrame(curves)
    tables = thesis_pseudo_replicated(curves, done)
    anova = tables["anova_pseudo"].set_index("metric").loc["best_iteration"]
    assert (anova.df_between, anova.df_within) == (2, 3 * 4 * 60 - 3)  # the thesis' df
    honest = one_way_anova(done, "best_iteration")
    # the same F times the copies' df ratio: (SSB / 2) / (SSW / 717) against (SSB / 2) / (SSW / 9)
    assert anova.F == pytest.approx(honest["F"] * (3 * 4 * 60 - 3) / (3 * 4 - 3), rel=1e-9)
    t1 = tables["table1_pseudo"]
    t1 = t1[t1.metric == "best_iteration"].set_index("variant")
    means = done.groupby("variant").best_iteration.mean()
    assert t1.loc["tv", "meandiff"] == pytest.approx(means["tv"] - means["original"])
    assert set(tables["anova_pseudo"].metric) == {"best_iteration", "best_reward"}


def test_table1_hypotheses_apply_the_plans_rule_to_both_analyses():
    from torchrl_varcur.analysis.thesis import table1_hypotheses

    push, reach = "PandaPushDense", "PandaReachDense"

    # The plan's four ANOVAs per analysis (2 envs x 2 metrics), in the order the analyses'
    # files hold them once concatenated (best_reward first, another metric between, an index
    # that is not 0..n-1), p given per (env, metric).
    def anovas(p, df_within):
        rows = []
        for env in (reach, push):
            for metric in ("best_reward", "final_eval_success", "best_iteration"):
                q = 1e-9 if metric == "final_eval_success" else p[(env, metric)]
                rows.append(
                    {"env": env, "metric": metric, "F": 1.0, "p": q}
                    | {"df_between": 6, "df_within": df_within}
                )
        return pd.DataFrame(rows, index=range(100, 100 + len(rows)))

    def ps(push_it, push_rew, reach_it, reach_rew):
        return {
            (push, "best_iteration"): push_it,
            (push, "best_reward"): push_rew,
            (reach, "best_iteration"): reach_it,
            (reach, "best_reward"): reach_rew,
        }

    per_run = anovas(ps(0.02, 0.3, 0.01, np.nan), 63)
    pseudo = anovas(ps(1e-4, 0.04, 1e-6, 0.5), 4193)
    out = table1_hypotheses(per_run, pseudo)
    keys = [(push, "best_iteration"), (push, "best_reward")]
    keys += [(reach, "best_iteration"), (reach, "best_reward")]
    assert list(zip(out.env, out.metric, strict=True)) == keys  # final_eval_success is not one
    out = out.set_index(["env", "metric"])
    # Holm by hand over all four, the undefined ANOVA as p = 1: 0.01, 0.02, 0.3, 1 ->
    # 0.04, 0.06, 0.6, 1.
    expected = {keys[0]: 0.06, keys[1]: 0.6, keys[2]: 0.04, keys[3]: 1.0}
    for key, value in expected.items():
        assert out.loc[key, "per_run_p_holm"] == pytest.approx(value), key
    assert np.isnan(out.loc[keys[3], "per_run_p"])  # the raw p stays as the analysis gave it
    assert out.per_run_rejects.tolist() == [False, False, True, False]
    # The thesis' method, the same Holm: 1e-6 * 4, 1e-4 * 3, 0.04 * 2 = 0.08, 0.5.
    expected = {keys[0]: 3e-4, keys[1]: 0.08, keys[2]: 4e-6, keys[3]: 0.5}
    for key, value in expected.items():
        assert out.loc[key, "pseudo_p_holm"] == pytest.approx(value), key
    assert out.pseudo_rejects.tolist() == [True, False, True, False]
    assert out.loc[keys[0], "pseudo_df_within"] == 4193
    # H2's artefact: the thesis' method rejects where one observation per run does not.
    assert out.artefact.tolist() == [True, False, False, False]
    # 0.001, 0.01, 0.3, 0.6 -> 0.004, 0.03, 0.6, 0.6: both reject Push best_iteration.
    again = table1_hypotheses(anovas(ps(0.001, 0.3, 0.01, 0.6), 63), pseudo)
    assert again.per_run_rejects.tolist() == [True, False, True, False]
    assert not again.artefact.any()
    # Clear errors before any test: a missing metric, one env only, an env twice, a
    # missing column, the two sides of different analyses.
    with pytest.raises(ValueError, match="best_reward"):
        table1_hypotheses(per_run[per_run.metric != "best_reward"], pseudo)
    with pytest.raises(ValueError, match="PandaPushDense"):
        table1_hypotheses(per_run[per_run.env == reach], pseudo[pseudo.env == reach])
    one = table1_hypotheses(per_run[per_run.env == reach], pseudo[pseudo.env == reach], envs=None)
    assert len(one) == 2
    with pytest.raises(ValueError, match="twice"):
        table1_hypotheses(pd.concat([per_run, per_run]), pseudo)
    with pytest.raises(ValueError, match="df_within"):
        table1_hypotheses(per_run.drop(columns="df_within"), pseudo)
    with pytest.raises(ValueError, match="df_between"):
        table1_hypotheses(per_run.assign(df_between=1), pseudo)


def test_table1_hypotheses_script_reads_one_analysis_per_env(tmp_path):
    # Two envs' analysis outputs as analyze.py writes them; the script's table and verdicts.
    for env, p in (("PandaPushDense", 0.2), ("PandaReachDense", 0.6)):
        d = tmp_path / env
        d.mkdir()
        rows = [
            {"env": env, "metric": m, "F": 1.0, "p": p, "df_between": 6, "df_within": 63}
            for m in ("best_iteration", "best_reward")
        ]
        pd.DataFrame(rows).to_csv(d / "anova.csv", index=False)
        pseudo = [{**r, "p": 1e-5, "df_within": 4193} for r in rows]
        pd.DataFrame(pseudo).to_csv(d / "anova_pseudo.csv", index=False)
    script = str(ROOT / "examples" / "table1_hypotheses.py")
    dirs = f"analyses={tmp_path / 'PandaPushDense'},{tmp_path / 'PandaReachDense'}"
    out = tmp_path / "hypotheses.csv"
    done = scripts.run([sys.executable, script, dirs, f"out={out}"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "H1 (one observation per run, no ANOVA rejects): holds" in done.stdout
    table = pd.read_csv(out)
    assert table.artefact.all() and len(table) == 4
    (tmp_path / "PandaReachDense" / "anova_pseudo.csv").unlink()
    missing = scripts.run([sys.executable, script, dirs], capture_output=True, text=True)
    assert missing.returncode != 0 and "anova_pseudo.csv" in missing.stderr
    unknown = scripts.run([sys.executable, script, dirs, "outt=x"], capture_output=True, text=True)
    assert unknown.returncode != 0 and "unknown option(s) ['outt']" in unknown.stderr


def test_script_args_and_read_tables_check_before_any_work(tmp_path, monkeypatch):
    from torchrl_varcur.analysis.cli import read_tables, script_args

    monkeypatch.setattr(sys, "argv", ["x.py", "a=1", "out=o"])
    assert dict(script_args("usage", ("a",), ("out",))) == {"a": 1, "out": "o"}
    with pytest.raises(SystemExit, match="^usage$"):
        script_args("usage", ("a", "b"))
    with pytest.raises(SystemExit, match=r"unknown option\(s\) \['out'\]"):
        script_args("usage", ("a",))
    for d, v in (("one", 1), ("two", 2)):
        (tmp_path / d).mkdir()
        pd.DataFrame({"v": [v]}).to_csv(tmp_path / d / "t.csv", index=False)
    tables = read_tables([tmp_path / "one", tmp_path / "two"], ("t",), "hint")
    assert tables["t"].v.tolist() == [1, 2]
    with pytest.raises(SystemExit, match=r"missing .*two/u\.csv.*\(what writes it\)"):
        read_tables([tmp_path / "two"], ("t", "u"), "what writes it")


@pytest.mark.parametrize(
    ("value", "low", "high"),
    [("touch_rate", 0.0, 1.0), ("cube_moved", 0.0, None), ("cycle_reward", None, None)],
)
def test_learning_curve_band_is_the_t_interval_clipped_to_the_values_range(
    tmp_path, monkeypatch, value, low, high
):
    # Two seeds at 1.0 and 0.8, then 0.1 and 0.0: means 0.9 and 0.05, standard errors 0.1 and
    # 0.05, t(0.975, 1 df) = 12.706: the intervals 0.9 +- 1.2706 and 0.05 +- 0.6353, which a
    # rate's band may not leave [0, 1] for, nor a distance's go below 0.
    curves = pd.DataFrame(
        {
            "env": "E",
            "variant": "v",
            "run_dir": ["a", "b", "a", "b"],
            "frames": [100, 100, 200, 200],
            value: [1.0, 0.8, 0.1, 0.0],
        }
    )
    drawn = []
    monkeypatch.setattr(figures, "save_figure", lambda fig, d, name: drawn.append(fig) or name)
    figures.learning_curves(curves, tmp_path, value)
    ax = drawn[0].axes[0]
    (band,) = ax.collections
    vertices = band.get_paths()[0].vertices
    half = 12.706204736174698 * np.array([0.1, 0.05])
    mean = np.array([0.9, 0.05])
    bounds = (-np.inf if low is None else low, np.inf if high is None else high)
    lower, upper = np.clip(mean - half, *bounds), np.clip(mean + half, *bounds)
    for frames, lo, hi in zip((100, 200), lower, upper, strict=True):
        ys = vertices[np.isclose(vertices[:, 0], frames), 1]
        assert ys.min() == pytest.approx(lo) and ys.max() == pytest.approx(hi)
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), mean)
    clipped = {"touch_rate": ", clipped to [0, 1]", "cube_moved": ", clipped below at 0"}
    assert ax.get_ylabel() == f"{value} (mean, 95% CI over seeds{clipped.get(value, '')})"


def test_every_outcome_curve_has_its_range():
    from torchrl_varcur.analysis.report import OUTCOME_CURVES

    assert set(figures.VALUE_RANGES) == set(OUTCOME_CURVES)


def test_the_analysis_leaves_the_callers_matplotlib_as_it_was(tmp_path):
    # A notebook that imports the analysis and draws its figures keeps its backend and its own
    # pyplot figures: the modules draw on matplotlib Figure objects, outside pyplot. (Their
    # import once switched the backend to Agg.)
    code = f"""
import matplotlib
matplotlib.use("pdf")
import matplotlib.pyplot as plt
import pandas as pd
plt.figure()
from torchrl_varcur.analysis import figures, study_report
runs = pd.DataFrame({{"env": ["e"] * 4, "variant": ["a", "a", "b", "b"],
                     "best_reward": [1.0, 2.0, 3.0, 4.0], "best_iteration": [1, 2, 3, 4]}})
print(matplotlib.get_backend(), plt.get_fignums(), figures.box_plots(runs, {str(tmp_path)!r}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["pdf", "[1]", "['boxes_e.png']"]
    assert (tmp_path / "boxes_e.png").stat().st_size > 0 and (tmp_path / "boxes_e.svg").is_file()


def _multirun_yaml(path: pathlib.Path, task: list[str], launcher: str = "", preset="angorapy"):
    path.mkdir(parents=True)
    target = f"{{_target_: hydra_plugins.{launcher}}}" if launcher else "{}"
    (path / "multirun.yaml").write_text(
        f"hydra:\n  overrides:\n    task: {task}\n  launcher: {target}\n"
        f"ppo: {{name: {preset}}}\ncycles: 60\nnum_envs: 12\n"
    )


def test_the_report_names_the_sweeps_of_a_directory_that_merges_several(tmp_path):
    from torchrl_varcur.analysis.report import _sweep_config

    common = ["ppo=angorapy", "env=panda_reach"]
    _multirun_yaml(tmp_path / "stage" / "tv", [*common, "variant=tv", "seed=10"], "x.Joblib")
    _multirun_yaml(tmp_path / "stage" / "original", [*common, "variant=original", "seed=0"])
    _multirun_yaml(tmp_path / "one", ["variant=ev"])
    assert _sweep_config(tmp_path / "stage") == [
        "2 Hydra sweeps (their multirun.yaml); in common: `ppo=angorapy`, "
        "`env=panda_reach`, ppo preset: `angorapy`, cycles: 60, num_envs: 12",
        "`original/`: `variant=original`, `seed=0`, launcher: `?`",
        "`tv/`: `variant=tv`, `seed=10`, launcher: `Joblib`",
    ]
    # One sweep: its own items, as before; none: said so.
    assert _sweep_config(tmp_path / "one") == [
        "`variant=ev`",
        "launcher: `?`",
        "ppo preset: `angorapy`, cycles: 60, num_envs: 12",
    ]
    # A sweep with parts below it: the sweep itself first, as `./`, each directory before
    # those below it.
    _multirun_yaml(tmp_path / "one" / "part", ["variant=ev", "seed=5"])
    _multirun_yaml(tmp_path / "one" / "a", ["seed=1"])
    _multirun_yaml(tmp_path / "one" / "a" / "b", ["variant=ev", "seed=1"])
    assert _sweep_config(tmp_path / "one") == [
        "4 Hydra sweeps (their multirun.yaml); in common: launcher: `?`, "
        "ppo preset: `angorapy`, cycles: 60, num_envs: 12",
        "`./`: `variant=ev`",
        "`a/`: `seed=1`",
        "`a/b/`: `variant=ev`, `seed=1`",
        "`part/`: `variant=ev`, `seed=5`",
    ]
    # One sweep below the directory: named; sweeps sharing nothing: said so.
    _multirun_yaml(tmp_path / "below" / "only", ["variant=tv"])
    assert _sweep_config(tmp_path / "below") == [
        "one Hydra sweep, in `only/`",
        "`variant=tv`",
        "launcher: `?`",
        "ppo preset: `angorapy`, cycles: 60, num_envs: 12",
    ]
    _multirun_yaml(tmp_path / "apart" / "x", ["seed=1"], "x.Joblib", preset="fast")
    _multirun_yaml(tmp_path / "apart" / "y", ["seed=2"])
    assert _sweep_config(tmp_path / "apart")[0] == (
        "2 Hydra sweeps (their multirun.yaml); in common: nothing"
    )
    (tmp_path / "empty").mkdir()
    assert _sweep_config(tmp_path / "empty") == [
        "(no multirun.yaml in it or below: not made by a Hydra sweep)"
    ]
