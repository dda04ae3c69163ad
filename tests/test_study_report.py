"""A study's report from hand-built records: the selection from screening, the tests on the
confirmation only, and the answer stated in words."""

import csv
import json
import pathlib

import pandas as pd
import pytest
import yaml
from scipy import stats as sps

from torchrl_varcur.analysis.study import solved_differences
from torchrl_varcur.analysis.study_report import _reach, answer, signal_reading, study_report

ROOT = pathlib.Path(__file__).resolve().parents[1]
TEMPLATE = (
    ROOT
    / "docs/results/decoy_calibration/sweep/env.delta=0.05,env=panda_reach_decoy,seed=6,variant=original"
)
EVERY = 5  # the template evaluates every 5 cycles


def _write(sweep, variant, seed, success_at, final, trapped, coeff=None, bonus=None):
    """A complete run whose evaluation success is 0 before cycle ``success_at`` and ``final``
    from there (None: never)."""
    config = yaml.safe_load((TEMPLATE / "config.yaml").read_text())
    summary = json.loads((TEMPLATE / "summary.json").read_text())
    config["seed"] = summary["seed"] = seed
    config["variant"]["name"] = variant
    realised = dict(config["realised"], variant=variant)
    if coeff is not None:
        key = "entropy_coeff" if variant == "original_entropy" else "variance_coeff"
        realised[key] = config["variant"][key] = coeff
        realised["variant"] = f"{variant}[{key}={coeff}]"
    config["realised"] = summary["realised"] = realised
    summary.update(variant=realised["variant"], final_eval_success=final)
    summary["final_eval_trapped"] = trapped
    name = f"seed={seed},variant={variant}" + (f",c={coeff}" if coeff is not None else "")
    run = sweep / name
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    (run / "summary.json").write_text(json.dumps(summary))
    with open(TEMPLATE / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        cycle = int(row["cycle"]) + 1
        if row["eval_success"] != "nan":
            reached = success_at is not None and cycle >= success_at
            row["eval_success"] = str(final if reached else 0.0)
        if bonus is not None:
            row["variance_bonus_mean"], row["variance_bonus_decoy"] = "1.0", str(bonus)
            row["variance_bonus_elsewhere"] = "1.0"
    with open(run / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    # Screening, seeds 0-3: tv solves most at c3 = 0.3.
    for seed in range(4):
        _write(root / "screening" / "original", "original", seed, None, 0.0, 1.0)
        for coeff, solved in ((0.06, seed < 1), (0.3, seed < 3)):
            final = 1.0 if solved else 0.0
            _write(root / "screening" / "tv", "tv", seed, 30 if solved else None, final, 0.0, coeff)
    # Confirmation, seeds 10-19: original solves 1 of 10 (at cycle 50), tv (0.3) 8 of 10.
    for seed in range(10, 20):
        ok = seed == 10
        _write(
            root / "confirmation" / "original",
            "original",
            seed,
            50 if ok else None,
            1.0 if ok else 0.0,
            0.0 if ok else 1.0,
        )
        ok = seed < 18
        _write(
            root / "confirmation" / "tv",
            "tv",
            seed,
            20 if ok else None,
            1.0 if ok else 0.2,
            0.0 if ok else 1.0,
            0.3,
            bonus=3.0,
        )
    return root


def test_the_report_confirms_on_fresh_seeds_and_says_so(records, tmp_path):
    tables = study_report(records, tmp_path, budget=60, title="t")
    selection = tables["selection"]
    picked = selection[selection.selected].set_index("variant_name").coefficient
    assert picked["tv"] == 0.3
    outcomes = tables["outcomes"].set_index("variant")
    assert outcomes.loc["original", "solved"] == 1
    tv = outcomes.loc["tv[variance_coeff=0.3]"]
    assert tv.solved == 8 and tv.runs == 10  # confirmation only: screening's seeds not counted
    mc = tables["mcnemar"].set_index("variant").loc["tv[variance_coeff=0.3]"]
    assert (mc.variant_only, mc.reference_only) == (7, 0)
    fts = tables["frames_to_solve"].set_index(["variant", "seed"])
    assert fts.loc[("original", 10), "frames"] == 50 * 2048
    assert not fts.loc[("original", 11), "event"]
    assert fts.loc[("original", 11), "frames"] == 60 * 2048  # censored at the budget
    signals = tables["signals"].set_index("variant")
    assert signals.loc["tv[variance_coeff=0.3]", "decoy_over_elsewhere"] == pytest.approx(3.0)
    headline = tables["headline"]
    assert list(headline.variant) == ["original", "tv (c3=0.3)"]
    assert list(headline["screening solved"]) == ["0/4", "3/4"]
    diff = tables["differences"].set_index("variant").loc["tv[variance_coeff=0.3]"]
    assert diff.difference == pytest.approx(0.7)
    assert headline["solved - original [95% CI, unadjusted]"].iloc[1].startswith("+0.70 [")
    # The fewest of 10 that Fisher's test tells from original's 1/10 (one variant: alpha).
    need = min(x for x in range(11) if sps.fisher_exact([[x, 10 - x], [1, 9]])[1] < 0.05)
    assert diff.detectable_first == diff.detectable_last == need
    text = (tmp_path / "report.md").read_text()
    assert f"with 10 runs a variant would have had to solve at least {need} of 10" in text
    assert "Plain PPO (original) solved 1 of 10 confirmation runs" in text
    assert "Solved significantly more often than original" in text
    assert "tv (c3=0.3) (8/10" in text
    for name in ("solved.png", "survival.png", "signal_places.png", "report.html"):
        assert (tmp_path / name).is_file(), name
    # Trapped (secondary): original 9/10, tv 2/10 (seeds 18, 19, where original is trapped too).
    trapped_p = sps.fisher_exact([[2, 8], [9, 1]])[1]
    assert tv.trapped == 2 and tv.trapped_fisher_p_holm == pytest.approx(trapped_p)
    mct = tables["mcnemar_trapped"].set_index("variant").loc["tv[variance_coeff=0.3]"]
    assert (mct.both, mct.variant_only, mct.reference_only, mct.neither) == (2, 0, 7, 1)
    assert mct.mcnemar_p == pytest.approx(2 * 0.5**7)
    assert headline["trapped Fisher p (Holm)"].iloc[1] == pytest.approx(trapped_p)
    assert f"tv (c3=0.3) less often (2/10; Fisher p = {trapped_p:.2g}, McNemar p = 0.016)" in text


def test_the_sparse_stage_is_reported_apart_and_exploratory(records, tmp_path):
    import shutil

    root = tmp_path / "records"
    shutil.copytree(records, root)
    for seed in (30, 31):  # original never solves; tv solves seed 30
        _write(root / "sparse" / "original", "original", seed, None, 0.0, 0.0)
        ok = seed == 30
        _write(root / "sparse" / "tv", "tv", seed, 40 if ok else None, float(ok), 0.0, 0.3)
    tables = study_report(root, tmp_path / "out", budget=60, title="t")
    sparse = tables["sparse_outcomes"].set_index("variant")
    assert (
        sparse.loc["original", "solved"] == 0
        and sparse.loc["tv[variance_coeff=0.3]", "solved"] == 1
    )
    assert (
        tables["sparse_mcnemar"].set_index("variant").loc["tv[variance_coeff=0.3]", "variant_only"]
        == 1
    )
    # the confirmation's tests do not see the sparse runs
    assert tables["outcomes"].set_index("variant").loc["original", "runs"] == 10
    text = (tmp_path / "out" / "report.md").read_text()
    assert "Exploratory: the sparse decoy" in text


def test_report_tables_print_whole_floats_whole():
    from torchrl_varcur.analysis.document import fmt_table

    shown = fmt_table(pd.DataFrame({"frames": [245760.0, 0.0], "p": [0.123456, float("nan")]}))
    assert list(shown.frames) == ["245760", "0"] and list(shown.p) == ["0.1235", "nan"]


def test_the_reach_sentence_gives_each_run_count_its_own_fewest_detectable():
    # original 4/20; tv ran 20 seeds, ev 19 (a stopped seed): each count is named with its own
    # run count, from scipy's Fisher test at alpha / 2 and at alpha.
    def runs(variant, solved, n):
        return [
            {"env": "D", "variant": variant, "seed": s, "final_eval_success": float(s < solved)}
            for s in range(n)
        ]

    done = pd.DataFrame(runs("original", 4, 20) + runs("tv", 5, 20) + runs("ev", 5, 19))
    diff = solved_differences(done)
    ref = pd.Series({"solved": 4, "runs": 20})
    (sentence,) = _reach(diff, ref)

    def fewest(n, threshold):
        return min(
            x for x in range(n + 1) if sps.fisher_exact([[x, n - x], [4, 16]])[1] < threshold
        )

    for n in (19, 20):
        assert (
            f"with {n} runs a variant would have had to solve at least {fewest(n, 0.025)} of {n}"
            in sentence
        )
        assert f"at least {fewest(n, 0.05)} even if every other variant" in sentence
    assert sentence.startswith("Exploratory, added after the plan")
    (full,) = _reach(diff, pd.Series({"solved": 20, "runs": 20}))
    assert "original solved every run" in full


def test_the_answer_of_a_task_without_a_decoy_has_no_trapped_sentence(records):
    from torchrl_varcur.analysis.study_report import study_tables

    tables = study_tables(records, budget=60)
    conf = tables["confirmation_runs"].assign(final_eval_trapped=float("nan"))
    tables["confirmation_runs"] = conf
    tables["outcomes"] = tables["outcomes"].assign(
        trapped=float("nan"), trapped_frac=float("nan"), trapped_fisher_p_holm=float("nan")
    )
    tables.pop("mcnemar_trapped")
    text = " ".join(answer(tables))
    assert "solved 1 of 10 confirmation runs." in text and "Trapped" not in text


def test_a_trapped_difference_only_the_paired_test_finds_is_said():
    from torchrl_varcur.analysis.study_report import _trapped

    ref = pd.Series({"variant": "original", "trapped": 9, "runs": 10, "trapped_frac": 0.9})
    others = pd.DataFrame(
        [
            {
                "variant": "tv",
                "trapped": 4,
                "runs": 10,
                "trapped_frac": 0.4,
                "trapped_fisher_p_holm": 0.06,
            }
        ]
    )
    tables = {"mcnemar_trapped": pd.DataFrame([{"variant": "tv", "mcnemar_p_holm": 0.03}])}
    (text,) = _trapped(tables, others, ref, str)
    assert "tv less often (4/10; Fisher not significant (p = 0.06), McNemar p = 0.03)" in text


def test_the_signal_sentences_name_where_it_is_large_and_the_weak_ones():
    signals = pd.DataFrame(
        [
            {
                "variant": "tv",
                "at_decoy": 0.5,
                "at_goal": 2.0,
                "elsewhere": 1.0,
                "decoy_over_elsewhere": 0.5,
                "goal_over_elsewhere": 2.0,
            }
        ]
    )
    scale = pd.DataFrame(
        [{"variant": "tv", "std_second_half": 0.002}, {"variant": "ev", "std_second_half": 0.2}]
    )
    where, how = signal_reading({"signals": signals, "signal_scale": scale}, {"tv": "tv (c3=0.3)"})
    assert "tv (c3=0.3) x0.50 at the decoy, x2.00 at the goal" in where
    assert "tv (c3=0.3) (0.002)" in how and "ev" not in how.split("for ")[-1]
    (every,) = signal_reading({"signals": signals.iloc[:0], "signal_scale": scale.iloc[1:]}, {})
    assert "Every signal's normalised std stayed above 0.1" in every
