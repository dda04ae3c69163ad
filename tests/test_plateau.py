"""The Push plateau's outcomes against the task's own draws and hand-computed cases."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from torchrl_varcur.analysis.plateau import (
    above_chance_table,
    chance_of_success,
    plateau_hypotheses,
    plateau_runs,
)


def test_chance_closed_form_against_monte_carlo_and_the_tasks_own_resets():
    from torchrl_varcur.envs import load

    chance = chance_of_success()
    assert chance == pytest.approx(0.075307, abs=1e-6)
    # against a million independent draws of goal and cube start in their 0.3 m squares
    u = np.random.default_rng(0).uniform(-0.15, 0.15, size=(1_000_000, 4))
    mc = (np.linalg.norm(u[:, :2] - u[:, 2:], axis=1) < 0.05).mean()
    assert mc == pytest.approx(chance, abs=4 * math.sqrt(chance * (1 - chance) / 1e6))
    # and against the task's own resets (the goal's and the cube's start, as drawn)
    env = load("PandaPushDense", random=np.random.RandomState(3))
    hits = []
    for _ in range(2000):
        obs = env.reset().observation
        hits.append(np.linalg.norm(obs["desired_goal"][:2] - obs["achieved_goal"][:2]) < 0.05)
    assert np.mean(hits) == pytest.approx(chance, abs=4 * math.sqrt(chance * (1 - chance) / 2000))
    with pytest.raises(ValueError, match="equal squares"):
        chance_of_success(goal_range=0.3, object_range=0.2)


def _runs():
    done = pd.DataFrame(
        {
            "run_dir": ["o0", "o1", "r0", "r1", "r2"],
            "env": ["PandaPushDense"] * 5,
            "variant": ["original", "original", "rnd", "rnd", "rnd"],
            "seed": [0, 1, 0, 1, 2],
            "final_eval_success": [2 / 32, 5 / 32, 6 / 32, 12 / 32, math.nan],
            "final_eval_touch_rate": [0.0, 0.0, 0.2, 0.3, math.nan],
        }
    )
    curves = []
    for run in done.run_dir:
        for cycle in range(150):
            touch = 0.1 if cycle < 50 else (0.02 if run.startswith("o") else 0.3)
            curves.append({"run_dir": run, "cycle": cycle, "touch_rate": touch, "cube_moved": 0.0})
    return done, pd.DataFrame(curves)


def test_runs_above_chance_and_late_touches_by_hand():
    done, curves = _runs()
    out = plateau_runs(done, curves, chance=0.0759, episodes=32, last=100).set_index("run_dir")
    # 6 of 32 is the smallest count whose one-sided binomial p is below 0.05 at 0.0759
    assert sps.binom.sf(5 - 1, 32, 0.0759) >= 0.05 > sps.binom.sf(6 - 1, 32, 0.0759)
    assert out.successes.tolist()[:4] == [2, 5, 6, 12]
    assert out.above_chance.tolist() == [False, False, True, True, None]  # r2: no evaluation
    assert out.loc["r0", "chance_p"] == pytest.approx(sps.binom.sf(5, 32, 0.0759))
    # the last 100 cycles are 50..149: 0.02 for original's, 0.3 for rnd's
    assert out.loc["o0", "touch_rate_last"] == pytest.approx(0.02)
    assert out.loc["r1", "touch_rate_last"] == pytest.approx(0.3)
    # a run shorter than the window gets no late means (not its whole curve's)
    short = plateau_runs(done, curves[curves.cycle < 99], 0.0759, 32, last=100)
    assert short.touch_rate_last.isna().all() and short.cube_moved_last.isna().all()


def test_above_chance_counts_get_fisher_against_original_with_holm():
    done, curves = _runs()
    # a third variant, 1 of 2 above chance: Holm over two tested variants
    extra = done[done.variant == "original"].assign(
        variant="noise", run_dir=["n0", "n1"], final_eval_success=[1 / 32, 7 / 32]
    )
    more = curves[curves.run_dir.isin(["o0", "o1"])].assign(
        run_dir=lambda d: d.run_dir.map({"o0": "n0", "o1": "n1"})
    )
    done, curves = pd.concat([done, extra]), pd.concat([curves, more])
    table = above_chance_table(plateau_runs(done, curves, 0.0759, 32)).set_index("variant")
    # rnd: 2 of the 2 runs with an evaluation (r2 had none); original 0 of 2; noise 1 of 2
    assert (table.loc["rnd", "runs"], table.loc["rnd", "above_chance"]) == (2, 2)
    assert table.loc["original", "above_chance"] == 0
    p_rnd = sps.fisher_exact([[2, 0], [0, 2]]).pvalue
    p_noise = sps.fisher_exact([[1, 1], [0, 2]]).pvalue
    assert table.loc["rnd", "fisher_p"] == pytest.approx(p_rnd)
    assert table.loc["noise", "fisher_p"] == pytest.approx(p_noise)
    # Holm: the smaller p times 2, the larger max(that, its own times 1)
    low, high = sorted([p_rnd, p_noise])
    holm = {p_rnd: None, p_noise: None}
    holm[low] = min(1.0, 2 * low)
    holm[high] = min(1.0, max(holm[low], high))
    assert table.loc["rnd", "fisher_p_holm"] == pytest.approx(holm[p_rnd])
    assert table.loc["noise", "fisher_p_holm"] == pytest.approx(holm[p_noise])
    assert math.isnan(table.loc["original", "fisher_p"])
    assert table.loc["rnd", "touch_rate_last"] == pytest.approx(0.3)


def test_the_committed_push_baseline_through_the_report(tmp_path):
    # original on PandaPushDense, 600 cycles x 5 seeds (docs/results/push_baseline/): the
    # cube barely moves and no run beats chance
    from torchrl_varcur.analysis import analyze

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    tables = analyze(root / "docs/results/push_baseline/sweep", tmp_path, bootstrap_reps=20)
    runs = tables["plateau_runs"].sort_values("seed")
    assert runs.successes.tolist() == [2, 0, 4, 0, 2] and not runs.above_chance.any()
    assert (runs.touch_rate_last < 0.05).all() and (runs.cube_moved_last < 0.01).all()
    assert tables["above_chance"].chance.iloc[0] == pytest.approx(0.0753, abs=1e-4)
    assert len(tables["plateau_skipped"]) == 0
    assert "The Push plateau" in (tmp_path / "report.md").read_text()


def test_only_unsplit_push_runs_enter_the_plateau_tables():
    from torchrl_varcur.analysis.report import _plateau

    done, curves = _runs()
    done = done.assign(eval_episodes=[32, 32, 32, 32, None], best_reward=-1.0)
    done.loc[0, "env"] = "PandaPushDense[object_range=0.2]"  # other ranges: another chance
    tables = _plateau(done, curves, reps=10)
    assert "o0" not in set(tables["plateau_runs"].run_dir)
    assert tables["plateau_skipped"].run_dir.tolist() == ["r2"]  # no eval_episodes
    assert _plateau(done.assign(env="PandaReachDense"), curves, reps=10) == {}


_VARIANTS = ("original", "noise", "tvad", "evad", "tdv", "tdvad", "rnd", "original_entropy")


def _label(v):
    # the analysis' labels carry the coefficient (not the reference's)
    special = {"original": "original", "rnd": "rnd[c_int=1.0]"}
    special["original_entropy"] = "original_entropy[entropy_coeff=0.1]"
    return special.get(v, f"{v}[variance_coeff=0.3]")


def _decision_tables(pairs, above):
    # pairs: (a, b, mean(b) - mean(a), p) as games_howell writes them (group2 - group1)
    gh = pd.DataFrame(
        [
            {"group1": _label(a), "group2": _label(b), "meandiff": d, "p_adj": p}
            for a, b, d, p in pairs
        ]
    ).assign(env="PandaPushDense", metric="touch_rate_last")
    # a secondary outcome's pair, rejecting, that the rule must not read
    other = gh.assign(metric="final_eval_touch_rate", meandiff=1.0, p_adj=0.0)
    counts = pd.DataFrame(
        [
            {"env": "PandaPushDense", "variant": _label(v), "above_chance": n, "fisher_p_holm": p}
            for v, (n, p) in above.items()
        ]
    )
    return pd.concat([gh, other], ignore_index=True), counts


def test_plateau_decision_rule_on_a_hand_built_case():
    pairs = [
        ("original", "tvad", 0.05, 0.01),  # higher, significant: helps (P1 fails)
        ("evad", "original", 0.05, 0.01),  # stored the other way: evad is lower, not help
        ("original", "tdv", 0.01, 0.6),  # touch n.s.; tdv helps by its count
        ("original", "tdvad", 0.2, float("nan")),  # undefined: rejects nothing
        ("original", "rnd", 0.3, 0.001),
        ("noise", "rnd", 0.25, 0.002),  # rnd helps and beats noise: P2 holds for it
        ("original", "original_entropy", 0.02, 0.3),
        ("original_entropy", "noise", 0.01, 0.9),  # entropy: not above noise
    ]
    above = {
        "original": (0, float("nan")),
        "noise": (1, 1.0),
        "tvad": (0, 1.0),
        "evad": (1, 1.0),
        "tdv": (7, 0.02),
        "tdvad": (9, 0.07),  # more, but not after Holm
        "rnd": (2, 1.0),
        "original_entropy": (8, 0.01),
    }
    gh, counts = _decision_tables(pairs, above)
    names = {_label(v): v for v in _VARIANTS}
    out = plateau_hypotheses(gh, counts, names).set_index("variant")
    assert out.index.tolist() == ["tvad", "evad", "tdv", "tdvad", "rnd", "original_entropy"]
    assert out.helps.to_dict() == {
        "tvad": True,
        "evad": False,
        "tdv": True,
        "tdvad": False,
        "rnd": True,
        "original_entropy": True,
    }
    assert out.loc["evad", "touch_vs_original"] == pytest.approx(-0.05)
    assert out.loc["tdv", "above_vs_original"] == 7
    assert out.loc["rnd", "touch_vs_noise"] == pytest.approx(0.25)
    assert out.loc["original_entropy", "touch_vs_noise"] == pytest.approx(-0.01)
    assert out.loc["rnd", "beats_noise"] and not out.loc["original_entropy", "beats_noise"]
    assert out.loc[["tvad", "tdv"], "beats_noise"].isna().all()  # P1 rows: not asked
    assert out.loc["rnd", "label"] == "rnd[c_int=1.0]"
    # P1 fails (tvad, tdv help); P2 holds for rnd only
    assert out[out.prediction == "P1"].helps.any()


def test_plateau_decision_rule_reads_directions_and_the_strict_level():
    # significant differences the wrong way help nothing; p = alpha does not reject
    pairs = [(a, b, 0.0, 0.9) for a, b in (("original", "tvad"), ("original", "evad"))]
    pairs += [
        ("original", "tdv", 0.1, 0.05),  # higher, p exactly at the level: not significant
        ("original", "tdvad", 0.0, 0.9),
        ("original", "rnd", 0.0, 0.9),
        ("noise", "rnd", 0.0, 0.9),
        ("original", "original_entropy", 0.1, 0.01),  # helps by its touch rate ...
        ("noise", "original_entropy", -0.1, 0.01),  # ... but touches less than noise
    ]
    above = {v: (8, 1.0) for v in _VARIANTS}
    above["tdvad"] = (0, 0.01)  # fewer runs above chance than original's 8, significantly
    above["original"] = (8, float("nan"))
    gh, counts = _decision_tables(pairs, above)
    out = plateau_hypotheses(gh, counts, {_label(v): v for v in _VARIANTS}).set_index("variant")
    assert out.loc["tdvad", "above_vs_original"] == -8 and not out.loc["tdvad", "helps"]
    assert not out.loc["tdv", "helps"]
    assert out.loc["original_entropy", "helps"]
    assert not out.loc["original_entropy", "beats_noise"]
    assert not out.helps.drop("original_entropy").any()


def test_plateau_decision_rule_through_the_analysis_tables():
    # per-run outcomes with unmistakable differences, through the real Games-Howell and
    # Fisher tables: rnd touches far more than all (and is above chance in 9 of 10 runs),
    # every other variant is original's plateau
    from torchrl_varcur.analysis.stats import games_howell

    rng = np.random.default_rng(0)
    rows = []
    for v in _VARIANTS:
        for seed in range(10):
            late = 0.3 if v == "rnd" else 0.02
            ok = v == "rnd" and seed > 0
            rows.append(
                {
                    "env": "PandaPushDense",
                    "variant": _label(v),
                    "seed": seed,
                    "touch_rate_last": late + rng.normal(0, 0.005),
                    "above_chance": ok,
                }
            )
    runs = pd.DataFrame(rows)
    gh = games_howell(runs, "touch_rate_last").assign(
        env="PandaPushDense", metric="touch_rate_last"
    )
    counts = above_chance_table(runs.assign(cube_moved_last=0.0))
    out = plateau_hypotheses(gh, counts, {_label(v): v for v in _VARIANTS}).set_index("variant")
    assert out.helps.to_dict() == {v: v == "rnd" for v in out.index}
    assert out.loc["rnd", "beats_noise"] and out.loc["rnd", "above_vs_original"] == 9
    assert out.loc["rnd", "touch_vs_original"] == pytest.approx(
        runs[runs.variant == _label("rnd")].touch_rate_last.mean()
        - runs[runs.variant == "original"].touch_rate_last.mean()
    )


def test_plateau_decision_rule_refuses_what_it_cannot_decide():
    gh, counts = _decision_tables([("original", "tvad", 0.05, 0.01)], {"original": (0, 1.0)})
    names = {_label(v): v for v in _VARIANTS}
    with pytest.raises(ValueError, match="no runs of"):
        plateau_hypotheses(gh, counts, {k: v for k, v in names.items() if v != "rnd"})
    with pytest.raises(ValueError, match="one label per variant"):
        plateau_hypotheses(gh, counts, {**names, "rnd[c_int=0.3]": "rnd"})
    full = {v: (0, 1.0) for v in _VARIANTS}
    with pytest.raises(ValueError, match="above-chance table has no row"):
        plateau_hypotheses(gh, counts, names)
    gh, counts = _decision_tables([("original", "tvad", 0.05, 0.01)], full)
    with pytest.raises(ValueError, match="no Games-Howell pair"):
        plateau_hypotheses(gh, counts, names)


def test_plateau_hypotheses_script_reads_an_analysis(tmp_path):
    import pathlib
    import sys

    from . import scripts

    pairs = [("original", v, 0.0, 0.9) for v in _VARIANTS[1:]]
    pairs += [("noise", v, 0.0, 0.9) for v in ("rnd", "original_entropy")]
    pairs[_VARIANTS.index("rnd") - 1] = ("original", "rnd", 0.3, 0.001)
    pairs[-2] = ("noise", "rnd", 0.28, 0.002)
    gh, counts = _decision_tables(pairs, {v: (0, 1.0) for v in _VARIANTS})
    gh.to_csv(tmp_path / "plateau_games_howell.csv", index=False)
    counts.to_csv(tmp_path / "above_chance.csv", index=False)
    runs = pd.DataFrame({"variant": [_label(v) for v in _VARIANTS], "variant_name": _VARIANTS})
    runs = runs.assign(status="complete", env="PandaPushDense")
    # a job that never started is labelled by its bare override: not a second label of rnd
    missing_job = {"variant": "rnd", "variant_name": "rnd", "status": "missing"}
    runs = pd.concat([runs, pd.DataFrame([{**missing_job, "env": "PandaPushDense"}])])
    runs.to_csv(tmp_path / "runs.csv", index=False)
    script = str(pathlib.Path(__file__).resolve().parents[1] / "examples/plateau_hypotheses.py")
    out = tmp_path / "hypotheses.csv"
    done = scripts.run(
        [sys.executable, script, f"analysis={tmp_path}", f"out={out}"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "): holds\n" in done.stdout and "holds for rnd\n" in done.stdout
    assert pd.read_csv(out).set_index("variant").helps.sum() == 1
    (tmp_path / "runs.csv").unlink()
    missing = scripts.run(
        [sys.executable, script, f"analysis={tmp_path}"], capture_output=True, text=True
    )
    assert missing.returncode != 0 and "runs.csv" in missing.stderr
