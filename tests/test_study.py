"""A study's statistics against hand computations: the selection rule, the paired exact
McNemar test, Kaplan-Meier and the log-rank test, the signal by place, Wilson intervals,
Newcombe's interval of a difference and the fewest solved runs Fisher's test detects."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from torchrl_varcur.analysis.outcomes import trapped
from torchrl_varcur.analysis.study import (
    frames_to_solve,
    paired_mcnemar,
    select_coefficients,
    signal_places,
    signal_scale,
    solved_differences,
    solved_fractions,
    survival,
)


def _runs(spec):
    """Rows of complete runs from ``{(variant, coefficient): [final success per seed]}``."""
    rows = []
    for (variant, coeff), values in spec.items():
        for seed, s in enumerate(values):
            c3 = coeff if variant not in ("original", "original_entropy") else 0.0
            c2 = coeff if variant == "original_entropy" else 0.0
            label = variant if coeff in (None, 0.06) else f"{variant}[{coeff}]"
            rows.append(
                {
                    "run_dir": f"{label}/{seed}",
                    "env": "D",
                    "variant": label,
                    "variant_name": variant,
                    "seed": seed,
                    "status": "complete",
                    "final_eval_success": s,
                    "variance_coeff": c3,
                    "entropy_coeff": c2,
                }
            )
    return pd.DataFrame(rows)


def test_the_selection_rule_takes_the_most_solved_and_breaks_ties_to_the_smaller():
    screening = _runs(
        {
            ("original", None): [0, 1, 0],
            ("evad", 0.06): [1, 0, 0],
            ("evad", 0.3): [1, 1, 0],  # most solved
            ("evad", 1.0): [0, 0, 0],
            ("tdv", 0.06): [0, 0, 0],
            ("tdv", 0.3): [1, 0, 0.6],  # tied with 1.0: the smaller wins
            ("tdv", 1.0): [1, 1, 0],
            ("original_entropy", 0.01): [0, 0, 0],  # all tied at 0: the smallest
            ("original_entropy", 0.1): [0, 0, 0.4],
        }
    )
    table = select_coefficients(screening)
    picked = table[table.selected].set_index("variant_name").coefficient
    assert picked["evad"] == 0.3
    assert picked["tdv"] == 0.3
    assert picked["original_entropy"] == 0.01
    assert math.isnan(picked["original"])
    assert table.selected.sum() == 4
    counts = table.set_index(["variant_name", "coefficient"]).solved
    assert counts[("tdv", 0.3)] == 2 and counts[("evad", 1.0)] == 0


def _exact_mcnemar(b, c):
    n = b + c
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n
    return min(1.0, 2 * tail)


def test_paired_mcnemar_is_the_binomial_test_on_discordant_seeds():
    ref = [0, 0, 0, 0, 1, 0, 0, 0, 1, 0]
    tv = [1, 1, 1, 0, 1, 1, 1, 0, 0, 1]  # tv only on 6 seeds, original only on 1
    ev = [0, 1, 0, 0, 1, 0, 0, 0, 1, 0]  # ev only on 1, original only on 0
    done = _runs({("original", None): ref, ("tv", 0.06): tv, ("ev", 0.06): ev})
    table = paired_mcnemar(done).set_index("variant")
    assert list(table.loc["tv", ["both", "variant_only", "reference_only", "neither"]]) == [
        1,
        6,
        1,
        2,
    ]
    assert table.loc["tv", "mcnemar_p"] == pytest.approx(_exact_mcnemar(6, 1), rel=1e-12)
    assert table.loc["ev", "mcnemar_p"] == pytest.approx(_exact_mcnemar(1, 0), rel=1e-12)
    p = sorted(table.mcnemar_p)
    holm = [min(1, 2 * p[0]), max(min(1, 2 * p[0]), p[1])]
    assert sorted(table.mcnemar_p_holm) == pytest.approx(holm)
    # The pairing is by seed: shuffling tv's rows changes nothing.
    shuffled = pd.concat([done[done.variant != "tv"], done[done.variant == "tv"].iloc[::-1]])
    again = paired_mcnemar(shuffled).set_index("variant")
    assert again.loc["tv", "mcnemar_p"] == table.loc["tv", "mcnemar_p"]


def test_paired_mcnemar_on_trapped_pairs_the_trapped_runs_not_the_solved():
    # Final success and trapped rate per seed: original trapped on 5 seeds, tv on 1 of them;
    # solved counts tie (0 each), so the solved test sees no discordant seed at all.
    ref_trapped = [0.9, 0.6, 1.0, 0.5, 0.7, 0.0, 0.2]
    tv_trapped = [0.1, 0.0, 0.0, 0.6, 0.0, 0.0, 0.4]
    done = _runs({("original", None): [0.0] * 7, ("tv", 0.06): [0.0] * 7})
    done["final_eval_trapped"] = ref_trapped + tv_trapped
    row = paired_mcnemar(done, outcome=trapped).set_index("variant").loc["tv"]
    # original only: seeds 0, 1, 2, 4; both: seed 3; tv only: none; neither: 5, 6
    assert (row.both, row.variant_only, row.reference_only, row.neither) == (1, 0, 4, 2)
    assert row.mcnemar_p == pytest.approx(_exact_mcnemar(0, 4), rel=1e-12)
    assert paired_mcnemar(done).set_index("variant").loc["tv", "mcnemar_p"] == 1.0


def _naive_logrank(t1, e1, t2, e2):
    """The log-rank statistic summed over the distinct event times, written out."""
    times = sorted({t for t, e in zip(t1 + t2, e1 + e2, strict=True) if e})
    o_minus_e, var = 0.0, 0.0
    for t in times:
        n1 = sum(x >= t for x in t1)
        n2 = sum(x >= t for x in t2)
        d1 = sum(x == t and e for x, e in zip(t1, e1, strict=True))
        d2 = sum(x == t and e for x, e in zip(t2, e2, strict=True))
        n, d = n1 + n2, d1 + d2
        o_minus_e += d1 - d * n1 / n
        if n > 1:
            var += d * (n1 / n) * (n2 / n) * (n - d) / (n - 1)
    chi2 = o_minus_e**2 / var
    return chi2, sps.chi2.sf(chi2, 1)


def test_frames_to_solve_kaplan_meier_and_log_rank_against_hand_computations():
    budget = 60
    # (variant, seed): evaluation successes at frames 10, 20, ..., 60.
    evals = {
        ("original", 0): [0, 0, 0, 0, 0, 0],
        ("original", 1): [0, 0, 0, 0.6, 1, 1],  # solved at 40
        ("original", 2): [0, 0, 0, 0, 0, 0.4],
        ("original", 3): [0, 0, 0, 0, 0, 0.5],  # solved at 60 (>= 0.5)
        ("evad", 0): [0, 0.5, 1, 1, 1, 1],  # 20
        ("evad", 1): [0, 0, 0.7, 0.2, 1, 1],  # 30: the first time counts
        ("evad", 2): [0, 0, 0, 0, 0, 0],
        ("evad", 3): [1, 1, 1, 1, 1, 1],  # 10
    }
    curves, done = [], []
    for (variant, seed), values in evals.items():
        run = f"{variant}/{seed}"
        done.append({"run_dir": run, "env": "D", "variant": variant, "seed": seed})
        for i, s in enumerate(values):
            curves.append({"run_dir": run, "frames": 10 * (i + 1), "eval_success": s})
            curves.append({"run_dir": run, "frames": 10 * (i + 1) + 5, "eval_success": math.nan})
    fts = frames_to_solve(pd.DataFrame(curves), pd.DataFrame(done), budget)
    got = {(r.variant, r.seed): (r.frames, r.event) for r in fts.itertuples()}
    assert got[("original", 1)] == (40, True) and got[("original", 3)] == (60, True)
    assert got[("original", 0)] == (60, False) and got[("evad", 1)] == (30, True)
    km, tests = survival(fts)
    evad = km[km.variant == "evad"].set_index("frames").unsolved
    # Kaplan-Meier by hand: 4 at risk; events at 10, 20, 30; one censored at 60.
    assert evad[0] == 1.0
    assert evad[10] == pytest.approx(3 / 4)
    assert evad[20] == pytest.approx(3 / 4 * 2 / 3)
    assert evad[30] == pytest.approx(3 / 4 * 2 / 3 * 1 / 2)
    assert evad[60] == evad[30] and list(evad.index) == [0, 10, 20, 30, 60]  # flat to the budget
    longer, _ = survival(fts, budget_frames=100)  # a budget past every run's last evaluation
    assert longer.groupby("variant").frames.max().to_dict() == {"evad": 100, "original": 100}
    original = km[km.variant == "original"].set_index("frames").unsolved
    assert original[40] == pytest.approx(3 / 4)
    assert original[60] == pytest.approx(3 / 4 * 2 / 3)  # 3 at risk at 60, one event
    t = {k: [got[(k, s)][0] for s in range(4)] for k in ("evad", "original")}
    e = {k: [got[(k, s)][1] for s in range(4)] for k in ("evad", "original")}
    chi2, p = _naive_logrank(t["evad"], e["evad"], t["original"], e["original"])
    row = tests.set_index("variant").loc["evad"]
    assert row.logrank_chi2 == pytest.approx(chi2, rel=1e-9)
    assert row.logrank_p == pytest.approx(p, rel=1e-9)
    assert row.reached == 3 and row.runs == 4


def test_signal_places_and_wilson_intervals_by_hand():
    curves = pd.DataFrame(
        {
            "run_dir": ["a", "a", "b", "b", "o", "o"],
            "env": ["D"] * 6,
            "variant": ["tv"] * 4 + ["original"] * 2,
            "variance_bonus_mean": [1.0, 3.0, 2.0, 2.0, np.nan, np.nan],
            "variance_bonus_decoy": [4.0, np.nan, 2.0, 4.0, np.nan, np.nan],
            "variance_bonus_elsewhere": [1.0, 1.0, 2.0, 2.0, np.nan, np.nan],
        }
    )
    done = pd.DataFrame({"run_dir": ["a", "b", "o"]})
    table = signal_places(curves, done).set_index("variant")
    assert list(table.index) == ["tv"]  # original has no signal
    assert table.loc["tv", "signal_mean"] == pytest.approx(2.0)
    assert table.loc["tv", "at_decoy"] == pytest.approx((4.0 + 3.0) / 2)  # NaN cycles skipped
    assert table.loc["tv", "decoy_over_elsewhere"] == pytest.approx(3.5 / 1.5)
    assert table.loc["tv", "runs"] == 2
    runs = _runs({("original", None): [1, 0, 0, 0, 0, 0, 0, 0, 0, 0]})
    row = solved_fractions(runs, "confirmation").iloc[0]
    n, p, z = 10, 0.1, sps.norm.ppf(0.975)
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * math.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    assert (row.ci_low, row.ci_high) == pytest.approx((centre - half, centre + half))
    assert row.solved == 1 and row.stage == "confirmation"


def test_the_budget_is_the_shortest_length_whose_classes_hold_to_twice_it():
    from torchrl_varcur.analysis.study import outcome_classes, stable_budget

    # (success, trapped) at cycles 60, 120, 240, 480 for four runs.
    history = {
        "a": [(0.0, 1.0), (0.0, 1.0), (0.0, 1.0), (0.0, 1.0)],  # trapped throughout
        "b": [(0.2, 0.0), (0.9, 0.0), (1.0, 0.0), (1.0, 0.0)],  # neither, then solved
        "c": [(0.0, 0.3), (0.0, 0.6), (0.0, 1.0), (0.0, 1.0)],  # neither, then trapped
        "d": [(0.0, 1.0), (0.0, 1.0), (0.0, 1.0), (0.8, 0.0)],  # escapes late
    }
    rows = []
    for run, values in history.items():
        for c, (s, t) in zip((60, 120, 240, 480), values, strict=True):
            rows.append({"run_dir": run, "cycle": c - 1, "eval_success": s, "eval_trapped": t})
            rows.append({"run_dir": run, "cycle": c - 2, "eval_success": np.nan})
    classes = outcome_classes(pd.DataFrame(rows), (60, 120, 240, 480))
    got = classes.set_index(["run_dir", "cycles"])["class"]
    assert got[("b", 60)] == "neither" and got[("b", 120)] == "solved"
    assert got[("c", 120)] == "trapped" and got[("d", 480)] == "solved"
    table = stable_budget(classes).set_index("budget")
    assert list(table.index) == [60, 120, 240]  # 480 has no 960
    assert table.loc[60, "changed_class"] == 2 and not table.loc[60, "stable"]
    assert table.loc[120, "changed_class"] == 0 and table.loc[120, "stable"]
    assert table.loc[240, "trapped_to_solved"] == 1 and table.loc[240, "stable"]
    assert not stable_budget(classes, max_changes=0).set_index("budget").loc[240, "stable"]


def _wilson(k, n, z=1.959963984540054):
    """Wilson's score interval, written out."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_how_sure_newcombes_interval_and_the_fewest_solved_runs_a_test_could_detect():
    ref = [1, 1, 1, 1] + [0] * 16  # original 4/20
    done = _runs(
        {
            ("original", None): ref,
            ("tv", 0.06): [1] * 5 + [0] * 15,  # 5/20
            ("ev", 0.06): [1] * 20,  # 20/20
            ("evad", 0.06): [0] * 10,  # 0/10: another n
        }
    )
    table = solved_differences(done).set_index("variant")
    assert list(table.index) == ["ev", "evad", "tv"]
    # Newcombe's hybrid score interval of p1 - p2 from the two Wilson intervals (Newcombe
    # 1998, method 10), by hand.
    for variant, k, n in (("tv", 5, 20), ("ev", 20, 20), ("evad", 0, 10)):
        (l1, u1), (l2, u2) = _wilson(k, n), _wilson(4, 20)
        p1, p2 = k / n, 4 / 20
        low = p1 - p2 - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
        high = p1 - p2 + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
        row = table.loc[variant]
        assert row.difference == pytest.approx(p1 - p2)
        assert (row.diff_ci_low, row.diff_ci_high) == pytest.approx((low, high), rel=1e-9)
    # The fewest solved runs (of the variant's n) whose two-sided Fisher p against 4/20
    # passes Holm's first step (alpha / 3 here) and its last (alpha): defined by scipy's test.
    for column, threshold in (("detectable_first", 0.05 / 3), ("detectable_last", 0.05)):
        for variant, n in (("tv", 20), ("evad", 10)):
            x = int(table.loc[variant, column])
            assert sps.fisher_exact([[x, n - x], [4, 16]])[1] < threshold
            assert sps.fisher_exact([[x - 1, n - x + 1], [4, 16]])[1] >= threshold
            assert x > 4 * n / 20
        assert table.loc["tv", column] == table.loc["ev", column]
    assert table.loc["tv", "detectable_first"] > table.loc["tv", "detectable_last"]
    # A hand case: 0/10 against 10/10, two-sided p = 2 / C(20, 10); nothing smaller exists,
    # so with a threshold below it no count out of 10 can be detected (NaN).
    assert sps.fisher_exact([[10, 0], [0, 10]])[1] == pytest.approx(2 / math.comb(20, 10))
    tiny = _runs({("original", None): [0] * 10, ("tv", 0.06): [1] * 10})
    assert solved_differences(tiny, alpha=1e-6).detectable_first.isna().all()
    assert solved_differences(tiny).detectable_first.iloc[0] == 5  # p(5/10 vs 0/10) = 0.033
    assert sps.fisher_exact([[5, 5], [0, 10]])[1] < 0.05 <= sps.fisher_exact([[4, 6], [0, 10]])[1]
    # Original solved every run: nothing can be better; no original: nothing to compare.
    full = _runs({("original", None): [1] * 10, ("tv", 0.06): [1] * 10})
    assert solved_differences(full)[["detectable_first", "detectable_last"]].isna().all().all()
    alone = solved_differences(_runs({("tv", 0.06): [1] * 10}))
    assert alone.empty and "detectable_first" in alone.columns


def test_signal_scale_is_each_runs_first_cycle_and_second_half_averaged_over_runs():
    # tv/0: 4 cycles, tv/1: 6 cycles (unequal: a pooled mean would weigh tv/1 more), tv/2 not
    # complete (not in done), and an original run without a signal.
    rows = []
    for run, stds, terms in (
        ("tv/0", [1.0, 0.2, 0.1, 0.3], [0.5, 0.1, 0.0, 0.2]),
        ("tv/1", [0.8, 0.4, 0.6, 0.5, 0.1, 0.3], [0.3, 0.1, 0.0, 0.2, 0.0, 0.4]),
        ("tv/2", [9.0, 9.0], [9.0, 9.0]),
        ("original/0", [float("nan")] * 4, [float("nan")] * 4),
    ):
        for cycle, (sd, term) in enumerate(zip(stds, terms, strict=True)):
            rows.append(
                {
                    "run_dir": run,
                    "env": "D",
                    "variant": run.split("/")[0],
                    "cycle": cycle,
                    "variance_bonus_std": sd,
                    "variance_term_mean": term,
                }
            )
    curves = pd.DataFrame(rows)
    done = pd.DataFrame({"run_dir": ["tv/0", "tv/1", "original/0"]})
    table = signal_scale(curves, done).set_index("variant")
    assert list(table.index) == ["tv"]
    row = table.loc["tv"]
    assert row.runs == 2
    assert row.std_first == pytest.approx((1.0 + 0.8) / 2)
    # second half: cycles 2-3 of tv/0, 3-5 of tv/1; each run's mean, then the runs' mean
    assert row.std_second_half == pytest.approx(((0.1 + 0.3) / 2 + (0.5 + 0.1 + 0.3) / 3) / 2)
    assert row.term_first == pytest.approx(0.4)
    assert row.term_second_half == pytest.approx(((0.0 + 0.2) / 2 + (0.2 + 0.0 + 0.4) / 3) / 2)
