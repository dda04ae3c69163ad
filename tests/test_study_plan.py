"""A study's plan: the sweeps each stage runs, its checks, and the checkout it runs from."""

import pathlib
import shutil
import subprocess
import sys

import pytest

from torchrl_varcur.studies import PlanError, StudyPlan, check_checkout

from . import scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]

PLAN = """
name: test study
code_commit: abc
budget: 60
common: [env=panda_reach_decoy, eval_every=10]
variants:
  original: {}
  evad:
    overrides: [variant=evad, form.bonus_norm=running_std]
    grid_key: variant.variance_coeff
    grid: [0.06, 0.3, 1.0]
  rnd:
    grid_key: variant.c_int
    grid: [0.06, 0.3]
    packed: false
stages:
  screening: {seeds: {first: 100, count: 10}, grid: all}
  confirmation: {seeds: {first: 200, count: 20}}
  sparse:
    seeds: {first: 400, count: 10}
    variants: [original, rnd]
    overrides: [env=panda_reach_decoy_sparse]
  disjoint:
    seeds: {first: 1000, count: 10, stride: 10}
    grid: all
"""


def _plan(tmp_path, text=PLAN) -> StudyPlan:
    path = tmp_path / "study.yaml"
    path.write_text(text)
    return StudyPlan.load(path)


def test_each_stage_becomes_one_multirun_per_variant(tmp_path):
    plan = _plan(tmp_path)
    screening = {s.variant: s for s in plan.sweeps("screening")}
    assert list(screening) == ["original", "evad", "rnd"]
    evad = screening["evad"]
    assert evad.directory == "screening/evad"
    assert evad.overrides == (
        "env=panda_reach_decoy",
        "eval_every=10",
        "cycles=60",
        "variant=evad",
        "form.bonus_norm=running_std",
        "variant.variance_coeff=0.06,0.3,1",
        "seed=100",
        "seeds=10",
        "env.num_threads=2",
    )
    assert screening["original"].overrides[3] == "variant=original"  # the default override
    rnd = screening["rnd"].overrides
    assert "variant.c_int=0.06,0.3" in rnd and "seed=range(100,110)" in rnd
    assert "hydra/launcher=joblib" in rnd and not any(o.startswith("seeds=") for o in rnd)
    with pytest.raises(PlanError, match="selected coefficient of evad"):
        plan.sweeps("confirmation")
    confirmation = {s.variant: s for s in plan.sweeps("confirmation", {"evad": 0.3, "rnd": 1.0})}
    assert "variant.variance_coeff=0.3" in confirmation["evad"].overrides
    assert "seed=200" in confirmation["evad"].overrides
    assert "seeds=20" in confirmation["evad"].overrides
    sparse = plan.sweeps("sparse", {"evad": 0.3, "rnd": 1.0})
    assert [s.variant for s in sparse] == ["original", "rnd"]
    assert sparse[1].overrides[0] == "env=panda_reach_decoy_sparse"  # replaces the common one
    assert "env=panda_reach_decoy" not in sparse[1].overrides
    cmd = sparse[1].command("py", "train.py", "/runs")
    assert cmd[:3] == ["py", "train.py", "-m"] and cmd[-1] == "hydra.sweep.dir=/runs/sparse/rnd"
    with pytest.raises(PlanError, match="unknown stage"):
        plan.sweeps("nope")
    # Seeds disjoint across variants (the thesis' unseeded runs): variant i at 1000 + 10 i.
    disjoint = {s.variant: s.overrides for s in plan.sweeps("disjoint")}
    assert "seed=1000" in disjoint["original"] and "seed=1010" in disjoint["evad"]
    assert "seed=range(1020,1030)" in disjoint["rnd"]


def test_a_plans_processes_split_its_packs_where_they_have_two_seeds_per_process(tmp_path):
    plan = _plan(tmp_path, PLAN.replace("budget: 60\n", "budget: 60\nprocesses: 2\n"))
    evad = {s.variant: s for s in plan.sweeps("screening")}["evad"].overrides
    assert evad[-4:] == ("seed=100", "seeds=10", "processes=2", "env.num_threads=1")
    rnd = {s.variant: s for s in plan.sweeps("screening")}["rnd"].overrides
    assert not any(o.startswith("processes=") for o in rnd)  # single runs: joblib's two
    # Seeds for fewer than two per process: one process, physics on 2 threads.
    small = _plan(tmp_path, PLAN.replace("budget: 60\n", "budget: 60\nprocesses: 6\n"))
    evad = {s.variant: s for s in small.sweeps("screening")}["evad"].overrides
    assert evad[-2:] == ("seeds=10", "env.num_threads=2")
    assert not any(o.startswith("processes=") for o in evad)
    assert _plan(tmp_path).processes == 1


@pytest.mark.parametrize(
    "edit, message",
    [
        (("budget: 60", "budget: 0"), "budget must be"),
        (("budget: 60\n", "budget: 60\nprocesses: 0\n"), "processes must be"),
        (("grid: [0.06, 0.3, 1.0]", "grid: [0.06, -0.3]"), "negative"),
        (("    grid_key: variant.c_int\n", ""), "needs both grid_key and grid"),
        (("count: 20", "count: 0"), "seeds.count >= 1"),
        (("variants: [original, rnd]", "variants: [original, tdv]"), "unknown variants"),
        (("stride: 10", "stride: 5"), "variants would share seeds"),
        (("code_commit: abc\n", ""), "missing"),
        (("  disjoint:", "  export:"), "a command of run_study.py"),
        (("  disjoint:", "  dis/joint:"), "letters, digits"),
        (("  screening: {seeds: {first: 100, count: 10}, grid: all}\n", ""), "no screening stage"),
    ],
)
def test_a_bad_plan_is_refused_before_anything_runs(tmp_path, edit, message):
    with pytest.raises(PlanError, match=message):
        _plan(tmp_path, PLAN.replace(*edit))


def test_the_study_runs_only_from_a_clean_checkout_of_its_code(tmp_path):
    def git(*args):
        return subprocess.run(
            ["git", "-C", str(tmp_path), *args], check=True, capture_output=True, text=True
        ).stdout.strip()

    git("init", "-q")
    git("config", "user.email", "t@t")
    git("config", "user.name", "t")
    (tmp_path / "torchrl_varcur").mkdir()
    (tmp_path / "torchrl_varcur" / "a.py").write_text("x = 1\n")
    git("add", ".")
    git("commit", "-qm", "code")
    code = git("rev-parse", "HEAD")
    (tmp_path / "PLAN.md").write_text("plan\n")
    git("add", ".")
    git("commit", "-qm", "plan")  # a docs-only commit after the code's: still the code
    check_checkout(tmp_path, code)
    (tmp_path / "torchrl_varcur" / "a.py").write_text("x = 2\n")
    with pytest.raises(PlanError, match="uncommitted changes"):
        check_checkout(tmp_path, code)
    git("commit", "-qam", "edit")
    with pytest.raises(PlanError, match="torchrl_varcur/a.py differ"):
        check_checkout(tmp_path, code)
    with pytest.raises(PlanError, match="does not hold"):
        check_checkout(tmp_path, "0" * 40)


def test_run_study_runs_any_stage_its_plan_names(tmp_path):
    # a plan's own stage names (the Table 1 study's reach, push, controls) are training stages
    plan = tmp_path / "study.yaml"
    plan.write_text(PLAN)
    cmd = [sys.executable, str(ROOT / "examples" / "run_study.py"), f"plan={plan}"]
    out = scripts.run(
        [*cmd, "stage=disjoint", f"runs={tmp_path}", "dry_run=true"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out.count("train.py -m") == 3 and "seed=1010" in out and "disjoint/evad" in out
    refused = scripts.run([*cmd, "stage=nope", f"runs={tmp_path}"], capture_output=True, text=True)
    assert refused.returncode != 0 and "unknown stage 'nope'" in refused.stderr


SELECTION = (
    "env,variant_name,coefficient,runs,solved,selected\n"
    "E,original,,10,2,True\n"
    "E,evad,0.06,10,3,False\n"
    "E,evad,0.3,10,5,True\n"
    "E,evad,1.0,10,4,False\n"
    "E,rnd,0.06,10,4,True\n"
    "E,rnd,0.3,10,4,False\n"
)


def test_a_stage_can_take_another_studys_selection(tmp_path):
    # part 2 of a question runs at part 1's coefficients: its exported selection.csv, given
    # from outside the clean checkout, checked, and copied into the stage's runs directory
    (tmp_path / "part2").mkdir()
    plan = tmp_path / "part2" / "study.yaml"
    plan.write_text(
        PLAN
        + "  push:\n    seeds: {first: 300, count: 10}\n    selection: ../part1/selection.csv\n"
    )
    runs = tmp_path / "runs"
    cmd = [sys.executable, str(ROOT / "examples" / "run_study.py"), f"plan={plan}", "stage=push"]
    cmd += [f"runs={runs}"]

    def run(*extra):
        return scripts.run([*cmd, *extra], capture_output=True, text=True)

    missing = run("dry_run=true")
    assert missing.returncode != 0 and "does not exist" in missing.stderr
    given = tmp_path / "elsewhere" / "selection.csv"
    given.parent.mkdir()
    given.write_text(SELECTION)
    out = run("dry_run=true", f"selection={given}")
    assert out.returncode == 0, out.stderr
    assert "variant.variance_coeff=0.3" in out.stdout and "variant.c_int=0.06" in out.stdout
    assert "seed=300" in out.stdout and "variant.variance_coeff=0.06" not in out.stdout
    assert not (runs / "selection.csv").exists()  # a dry run writes nothing
    # refused: a partial screening (rnd at one value), two envs, no selected row
    for bad, message in [
        (SELECTION.replace("E,rnd,0.3,10,4,False\n", ""), "not complete"),
        (SELECTION.replace("E,rnd,0.3,10,4,False", "F,rnd,0.3,10,4,False"), "one env"),
        (SELECTION.replace("E,evad,0.3,10,5,True", "E,evad,0.3,10,5,False"), "exactly one"),
        (SELECTION.replace("E,evad,1.0,10,4", "E,evad,1.0,9,4"), "not complete"),
        (SELECTION.replace(",10,", ",9,", 4), "not complete"),  # original, evad: 9; rnd: 10
        (SELECTION.replace("E,evad,0.3,10,5,True", "E,evad,0.3,10,5,maybe"), "True or False"),
    ]:
        given.write_text(bad)
        refused = run("dry_run=true", f"selection={given}")
        assert refused.returncode != 0 and message in refused.stderr, (message, refused.stderr)
    with pytest.raises(PlanError, match="takes no selection"):
        _plan(tmp_path, PLAN.replace("grid: all}", "grid: all, selection: x.csv}", 1))


def test_a_stage_resumed_with_another_selection_is_refused(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("run_study", ROOT / "examples" / "run_study.py")
    run_study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run_study)
    plan = _plan(
        tmp_path, PLAN + "  push:\n    seeds: {first: 300, count: 10}\n    selection: s.csv\n"
    )
    (tmp_path / "s.csv").write_text(SELECTION)
    runs = tmp_path / "runs"
    assert run_study.stage_selection(plan, "push", runs) == {"evad": 0.3, "rnd": 0.06}
    assert (runs / "selection.csv").read_text() == SELECTION  # the stage's record
    other = tmp_path / "other.csv"
    other.write_text(
        SELECTION.replace("0.3,10,5,True", "0.3,10,5,False").replace(
            "1.0,10,4,False", "1.0,10,6,True"
        )
    )
    with pytest.raises(PlanError, match="another selection"):
        run_study.stage_selection(plan, "push", runs, other)
    # resumed without selection=: the record the stage began with
    (tmp_path / "s.csv").unlink()
    assert run_study.stage_selection(plan, "push", runs) == {"evad": 0.3, "rnd": 0.06}
    with pytest.raises(PlanError, match="takes no selection="):
        run_study.stage_selection(plan, "disjoint", runs, other)


def test_export_copies_only_the_stages_named(tmp_path, monkeypatch):
    import importlib.util

    spec = importlib.util.spec_from_file_location("run_study", ROOT / "examples" / "run_study.py")
    run_study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run_study)
    plan = _plan(tmp_path)
    runs, out = tmp_path / "runs", tmp_path / "out"
    for stage in ("screening", "disjoint"):
        for variant in ("original", "evad"):
            (runs / stage / variant).mkdir(parents=True)
    copied = []

    def fake_export(sweep, dst):  # export_records' own copy is tested in test_analysis
        dst.mkdir(parents=True)
        copied.append(f"{sweep.parent.name}/{sweep.name}")
        return 1

    monkeypatch.setattr(run_study, "export_records", fake_export)
    (out / "screening" / "evad").mkdir(parents=True)
    (out / "screening" / "evad" / "old").write_text("an earlier export")
    run_study.export(plan, runs, out, only=["disjoint"])
    assert copied == ["disjoint/evad", "disjoint/original"]
    assert (out / "screening" / "evad" / "old").is_file()  # a stage not named stays as it was
    run_study.export(plan, runs, out)  # every stage: replaces the earlier export
    assert sorted(copied[2:]) == ["disjoint/evad", "disjoint/original"] + [
        "screening/evad",
        "screening/original",
    ]
    assert not (out / "screening" / "evad" / "old").exists()
    before = list(copied)
    for only in (["disjoint", "nope"], [], "nope"):
        with pytest.raises(PlanError, match="only= must name stages"):
            run_study.export(plan, runs, out, only=only)
    with pytest.raises(PlanError, match=r"no sweeps in .*\['confirmation'\]"):
        run_study.export(plan, runs, out, only=["disjoint", "confirmation"])  # not begun
    assert copied == before  # refused before any copy
    run_study.export(plan, runs, out, only=["disjoint", "disjoint"])
    assert copied[len(before) :] == ["disjoint/evad", "disjoint/original"]  # each stage once
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "run_study.py"),
        f"plan={tmp_path / 'study.yaml'}",
    ]
    refused = scripts.run(
        [*cmd, "stage=disjoint", f"runs={runs}", "only=disjoint"], capture_output=True, text=True
    )
    assert refused.returncode != 0 and "only= is an option of stage=export" in refused.stderr
    listed = scripts.run(  # only=a,b on the command line: two names
        [*cmd, "stage=export", f"runs={runs}", "only=screening,nope"],
        capture_output=True,
        text=True,
    )
    assert listed.returncode != 0 and "not ['nope']" in listed.stderr, listed.stderr
    report = scripts.run([*cmd, "stage=report", "only=disjoint"], capture_output=True, text=True)
    assert report.returncode != 0 and "only= is an option of stage=export" in report.stderr
    shutil.rmtree(out)
    exported = scripts.run(  # the real export, only=[...] on the command line
        [*cmd, "stage=export", f"runs={runs}", "only=[disjoint]"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert exported.returncode == 0, exported.stderr
    out = tmp_path  # the plan's directory
    assert sorted(p.name for p in (out / "disjoint").iterdir()) == ["evad", "original"]
    assert not (out / "screening").exists()


COMMITTED_PLANS = sorted((ROOT / "docs" / "results").glob("*/study*.yaml"))


@pytest.mark.parametrize("path", COMMITTED_PLANS, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_committed_plan_gives_its_sweeps(path):
    """Each pre-registered plan loads, and every stage turns into its sweeps (with the
    committed selection where it takes one): a plan that cannot run is caught before its
    study is started."""
    from torchrl_varcur.studies.selection import read_selection

    plan = StudyPlan.load(path)
    for stage, spec in plan.stages.items():
        selected = None
        if spec.get("grid") != "all":
            selected, _ = read_selection(
                plan.selection_path(stage) or path.parent / "selection.csv", plan, stage
            )
        sweeps = plan.sweeps(stage, selected)
        assert [s.variant for s in sweeps] == [v.name for v in plan.stage_variants(stage)]
        for s in sweeps:
            assert f"cycles={plan.budget}" in s.overrides
            assert any(o.startswith(("seed=", "seed=range(")) for o in s.overrides)


def test_the_push_extension_runs_part_1s_best_two_at_their_coefficients():
    """study_thesis_length.yaml by its rule, against the decoy confirmation's committed counts
    (rnd 13/20, noise 4/20 the runner-up) and selection (rnd c_int 1, noise c3 0.3)."""
    import pandas as pd

    from torchrl_varcur.studies.selection import read_selection

    decoy = ROOT / "docs" / "results" / "decoy_study"
    solved = pd.read_csv(decoy / "headline.csv").set_index("variant")["solved"]
    solved.index = solved.index.str.split(" ").str[0]
    candidates = ["original_entropy", "noise", "tvad", "evad", "tdv", "tdvad", "rnd"]
    counts = {v: int(solved[v].split("/")[0]) for v in candidates}
    best_two = sorted(candidates, key=lambda v: (-counts[v], candidates.index(v)))[:2]
    # (no tie at the cut, so the Fisher p tie-break is not reached)
    assert sorted(counts.values(), reverse=True)[1] > sorted(counts.values(), reverse=True)[2]
    plan = StudyPlan.load(ROOT / "docs" / "results" / "push_study" / "study_thesis_length.yaml")
    assert {v.name for v in plan.stage_variants("thesis_length")} == {"original", *best_two}
    selected, _ = read_selection(plan.selection_path("thesis_length"), plan, "thesis_length")
    assert selected == {"noise": 0.3, "rnd": 1.0}
