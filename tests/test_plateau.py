"""The Push plateau's outcomes against the task's own draws and hand-computed cases."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from torchrl_varcur.analysis.plateau import above_chance_table, chance_of_success, plateau_runs


def test_chance_is_the_tasks_own_goal_and_cube_draws():
    from torchrl_varcur.envs import load

    env = load("PandaPushDense", random=np.random.RandomState(3))
    hits = []
    for _ in range(400):
        obs = env.reset().observation  # the task draws the goal, then the cube's start
        hits.append(np.linalg.norm(obs["desired_goal"][:2] - obs["achieved_goal"][:2]) < 0.05)
    assert chance_of_success(draws=400, seed=3) == pytest.approx(np.mean(hits), abs=1e-12)
    assert 0.0 < chance_of_success(draws=400, seed=3)
    # the committed plan's number: 100,000 draws from RandomState(0)
    assert chance_of_success() == 0.0759


def _runs():
    done = pd.DataFrame(
        {
            "run_dir": ["o0", "o1", "r0", "r1", "r2"],
            "env": ["PandaPushDense"] * 5,
            "variant": ["original", "original", "rnd", "rnd", "rnd"],
            "seed": [0, 1, 0, 1, 2],
            "final_eval_success": [2 / 32, 5 / 32, 6 / 32, 12 / 32, math.nan],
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
    assert out.above_chance.tolist() == [False, False, True, True, False]
    assert out.loc["r0", "chance_p"] == pytest.approx(sps.binom.sf(5, 32, 0.0759))
    # the last 100 cycles are 50..149: 0.02 for original's, 0.3 for rnd's
    assert out.loc["o0", "touch_rate_last"] == pytest.approx(0.02)
    assert out.loc["r1", "touch_rate_last"] == pytest.approx(0.3)


def test_above_chance_counts_get_fisher_against_original_with_holm():
    done, curves = _runs()
    table = above_chance_table(plateau_runs(done, curves, 0.0759, 32)).set_index("variant")
    assert table.loc["original", "above_chance"] == 0 and table.loc["rnd", "above_chance"] == 2
    expected = sps.fisher_exact([[2, 1], [0, 2]]).pvalue  # rnd 2 of 3, original 0 of 2
    assert table.loc["rnd", "fisher_p"] == pytest.approx(expected)
    assert table.loc["rnd", "fisher_p_holm"] == pytest.approx(expected)  # one variant tested
    assert math.isnan(table.loc["original", "fisher_p"])


def test_the_committed_push_baseline_through_the_report(tmp_path):
    # original on PandaPushDense, 600 cycles x 5 seeds (docs/results/push_baseline/): the
    # cube barely moves and no run beats chance
    from torchrl_varcur.analysis import analyze

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    tables = analyze(root / "docs/results/push_baseline/sweep", tmp_path, bootstrap_reps=20)
    runs = tables["plateau_runs"]
    assert len(runs) == 5 and not runs.above_chance.any()
    assert runs.successes.tolist() == [round(s * 32) for s in runs.final_eval_success]
    assert (runs.touch_rate_last < 0.05).all() and (runs.cube_moved_last < 0.01).all()
    assert tables["above_chance"].chance.iloc[0] == 0.0759
    assert "The Push plateau" in (tmp_path / "report.md").read_text()
