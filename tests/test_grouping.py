"""The analysis groups runs by their realised configuration, and keeps envs apart.

A hand-built sweep (records written from a committed run's, no training): two envs, two
learning rates, ``original`` and ``tv``, two seeds each, plus ``evad`` at two strengths on
one env. Every statistic is checked against means computed here from the scores written.
"""

import json
import pathlib
import shutil

import numpy as np
import pandas as pd
import pytest
import yaml

from torchrl_varcur.analysis import analyze, collect_runs
from torchrl_varcur.analysis.robust import POOLED, iqm_table
from torchrl_varcur.objectives.variants import Form, Variant, realise

ROOT = pathlib.Path(__file__).resolve().parents[1]
STUDY = ROOT / "docs" / "results" / "panda_reach_fast" / "study_reach"
ENVS = ("PandaReachDense", "PandaPushDense")
LRS = (1e-3, 3e-4)


def _score(env: str, variant: str, lr: float, seed: int) -> float:
    # Each factor moves the score a lot, so that pooling any two groups shows in the means.
    base = {"PandaReachDense": 0.8, "PandaPushDense": 0.1}[env]
    return base + (0.1 if variant == "tv" else 0.0) - (0.3 if lr == 3e-4 else 0.0) + 0.01 * seed


def _write_run(sweep, env, variant, lr, seed, score, coeff=None, extra=None) -> None:
    src = STUDY / f"env=panda_reach,seed=0,variant={variant}"
    config = yaml.safe_load((src / "config.yaml").read_text())
    summary = json.loads((src / "summary.json").read_text())
    config["env"]["name"] = summary["env"] = env
    config["ppo"]["lr"] = lr
    config["seed"] = summary["seed"] = seed
    name = f"env={env},ppo.lr={lr},seed={seed},variant={variant}"
    for key, value in (extra or {}).items():
        group, _, field = key.partition(".")
        config[group][field] = value
        name += f",{key}={value}"
    if coeff is not None:
        config["variant"]["variance_coeff"] = coeff
        name += f",variant.variance_coeff={coeff}"
    # What the trainer writes: the variant and form as realised, labelled by what differs
    # from the tables (evad[variance_coeff=0.3]).
    realised = realise(Variant(**config["variant"]), Form(**config["form"])).to_dict()
    config["realised"] = summary["realised"] = realised
    summary.update(variant=realised["variant"], form=realised["form"])
    config["overrides"] = name.split(",")
    summary.update(final_eval_success=score, best_reward=-10 + score, best_iteration=30)
    run = sweep / name
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    (run / "summary.json").write_text(json.dumps(summary))
    shutil.copy(src / "metrics.csv", run / "metrics.csv")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    sweep = tmp_path_factory.mktemp("sweep")
    for env in ENVS:
        for variant in ("original", "tv"):
            for lr in LRS:
                for seed in (0, 1):
                    _write_run(sweep, env, variant, lr, seed, _score(env, variant, lr, seed))
    for coeff, shift in ((0.06, 0.0), (0.3, 0.05)):
        for seed in (0, 1):
            score = _score("PandaReachDense", "original", 1e-3, seed) + shift
            _write_run(sweep, "PandaReachDense", "evad", 1e-3, seed, score, coeff)
    return sweep


def test_a_setting_key_splits_the_env_and_a_variant_key_splits_the_variant(sweep):
    runs, curves = collect_runs(sweep)
    assert len(runs) == 20 and (runs.status == "complete").all()
    groups = runs.groupby(["env", "variant"]).size().to_dict()
    for env in ENVS:
        for lr in ("0.001", "0.0003"):
            for variant in ("original", "tv"):
                assert groups[(f"{env}[ppo.lr={lr}]", variant)] == 2
    # c3 = 0.06 is evad's own; 0.3 is filed under the label the record gives it.
    assert groups[("PandaReachDense[ppo.lr=0.001]", "evad")] == 2
    assert groups[("PandaReachDense[ppo.lr=0.001]", "evad[variance_coeff=0.3]")] == 2
    assert set(runs.env_name) == set(ENVS)
    evad = runs[runs.variant_name == "evad"]
    assert set(evad.split_by) == {"ppo.lr", "variance_coeff,ppo.lr"}
    assert set(runs[runs.variant_name == "tv"].split_by) == {"ppo.lr"}
    # The curves carry the same labels as their runs.
    labels = runs.set_index("run_dir")
    for column in ("env", "variant"):
        assert (curves[column].to_numpy() == labels.loc[curves.run_dir, column].to_numpy()).all()


def test_every_statistic_is_per_setting_and_env(sweep, tmp_path):
    tables = analyze(sweep, tmp_path, bootstrap_reps=50)
    done = tables["runs"]
    iqm = tables["iqm"]
    iqm = iqm[iqm.metric == "final_eval_success"].set_index(["env", "variant"])
    summary = tables["summary"]
    summary = summary[summary.metric == "final_eval_success"].set_index(["env", "variant"])
    for env in ENVS:
        for lr, label in zip(LRS, ("0.001", "0.0003"), strict=True):
            setting = f"{env}[ppo.lr={label}]"
            for variant in ("original", "tv"):
                expected = np.mean([_score(env, variant, lr, s) for s in (0, 1)])
                # Two runs: the IQM trims nothing; a pooled IQM would mix envs or rates.
                assert iqm.loc[(setting, variant), "iqm"] == pytest.approx(expected)
                assert iqm.loc[(setting, variant), "runs"] == 2
                assert summary.loc[(setting, variant), "runs"] == 2
            diff = summary.loc[(setting, "tv"), "diff_vs_original"]
            assert diff == pytest.approx(0.1)
    anova = tables["anova"]
    assert len(anova) == 4 * 3  # four settings, three metrics
    by_setting = anova.set_index(["env", "metric"])
    assert by_setting.loc[("PandaPushDense[ppo.lr=0.001]", "best_reward"), "df_within"] == 2
    # original, tv and the two evad groups: 8 runs, 4 groups.
    assert by_setting.loc[("PandaReachDense[ppo.lr=0.001]", "best_reward"), "df_within"] == 4
    improvement = tables["improvement"].set_index(["env", "variant", "metric"])
    key = ("PandaPushDense[ppo.lr=0.0003]", "tv", "final_eval_success")
    assert improvement.loc[key, "p_improvement"] == 1.0  # 0.1 better on both seeds
    outcomes = tables["outcomes"]
    assert set(outcomes.env) == set(done.env)
    profiles = tables["profiles"]
    assert set(profiles.env) == set(done.env)
    groups = tables["groups"]
    assert len(groups) == 4 * 2 + 2  # every group was split by the rate; evad by its strength
    text = (tmp_path / "report.md").read_text()
    assert "PandaReachDense's runs differ in a number-changing key outside the variants" in text
    assert "the runs of evad are 2 groups, never pooled (evad, evad[variance_coeff=0.3])" in text
    for env in ENVS:
        assert (tmp_path / f"iqm_{env}[ppo.lr=0.001].png").is_file()
        assert (tmp_path / f"profiles_{env}[ppo.lr=0.0003].png").is_file()


def test_pooling_envs_is_an_explicit_choice():
    data = pd.DataFrame(
        {
            "env": ["A"] * 4 + ["B"] * 4,
            "variant": ["v"] * 8,
            "score": [0.0, 0.1, 0.2, 0.3, 10.0, 10.1, 10.2, 10.3],
        }
    )
    per_env = iqm_table(data, "score", reps=20).set_index("env")
    assert per_env.loc["A", "iqm"] == pytest.approx(0.15)
    assert per_env.loc["B", "iqm"] == pytest.approx(10.15)
    pooled = iqm_table(data, "score", reps=20, pool_envs=True)
    assert list(pooled.env) == [POOLED]
    assert pooled.iqm.iloc[0] == pytest.approx(np.mean([0.2, 0.3, 10.0, 10.1]))


def test_reading_a_sweep_imports_neither_torch_nor_mujoco():
    import subprocess
    import sys

    sweep = ROOT / "docs" / "results" / "decoy_calibration" / "budget" / "sweep"
    code = (
        "import sys\n"
        "import torchrl_varcur.analysis as a\n"
        f"runs, curves = a.collect_runs({str(sweep)!r})\n"
        "assert len(runs) == 10 and (runs.status == 'complete').all(), runs\n"
        "heavy = [m for m in ('torch', 'mujoco', 'dm_control', 'torchrl', 'tensordict') "
        "if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_a_key_that_splits_original_splits_the_env_so_every_variant_keeps_its_reference(
    tmp_path,
):
    # form.truncation_as_termination over the whole sweep: original's runs differ in it, so
    # each value is a setting with its own original (else no group would be 'original').
    for flag in (True, False):
        for variant in ("original", "tv"):
            for seed in (0, 1):
                extra = {"form.truncation_as_termination": flag}
                _write_run(tmp_path, ENVS[0], variant, 1e-3, seed, 0.5, extra=extra)
    runs, _ = collect_runs(tmp_path)
    assert set(runs.variant) == {"original", "tv"}
    assert set(runs.env) == {
        f"{ENVS[0]}[form.truncation_as_termination=true]",
        f"{ENVS[0]}[form.truncation_as_termination=false]",
    }


def test_a_job_that_failed_before_its_record_is_filed_with_its_siblings(tmp_path):
    for seed in (0, 1):
        _write_run(tmp_path, ENVS[0], "evad", 1e-3, seed, 0.5, coeff=0.3)
    # A job refused before writing a record: only Hydra's composed config and an error.
    failed = tmp_path / "failed"
    (failed / ".hydra").mkdir(parents=True)
    config = yaml.safe_load((tmp_path.glob("*seed=0*").__next__() / "config.yaml").read_text())
    config = {k: v for k, v in config.items() if k not in ("realised", "overrides")}
    config["seed"] = 2
    (failed / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    (failed / "error.txt").write_text("RuntimeError: boom\n")
    runs, _ = collect_runs(tmp_path)
    assert set(runs.variant) == {"evad[variance_coeff=0.3]"}  # one group: the complete runs
    assert dict(zip(runs.seed, runs.status, strict=True)) == {
        0: "complete",
        1: "complete",
        2: "failed",
    }


def test_presets_name_their_keys_and_long_labels_make_short_file_names(tmp_path):
    from torchrl_varcur.analysis.figures import MAX_NAME, file_name

    fast = STUDY / "env=panda_reach,seed=0,variant=original"
    for preset in ("fast", "angorapy"):
        for seed in (0, 1):
            _write_run(tmp_path, ENVS[0], "original", 1e-3, seed, 0.5)
            run = max(tmp_path.iterdir(), key=lambda d: d.stat().st_mtime_ns)
            config = yaml.safe_load((run / "config.yaml").read_text())
            if preset == "angorapy":
                config["ppo"].update(name="angorapy", frames_per_cycle=6144, minibatch_size=64)
                config["ppo"].update(epochs=3, advantage_norm_scope="worker", policy_out_gain=1.0)
                config.update(cycles=500, num_envs=12)
            run.rename(tmp_path / f"{preset},{run.name}")
            (tmp_path / f"{preset},{run.name}" / "config.yaml").write_text(yaml.safe_dump(config))
    assert fast.is_dir()
    runs, _ = collect_runs(tmp_path)
    assert set(runs.env) == {f"{ENVS[0]}[ppo.name=angorapy]", f"{ENVS[0]}[ppo.name=fast]"}
    long = (
        "curves_" + "PandaReachDecoyDense[" + ",".join(f"ppo.k{i}=0.001" for i in range(40)) + "]"
    )
    short = file_name(long)
    assert len(short.encode()) <= MAX_NAME and short != file_name(long + "x")
    assert file_name("curves_PandaReachDense") == "curves_PandaReachDense"


def test_provenance_names_commits_and_cpus():
    from torchrl_varcur.analysis.collect import made_by

    sha = "0123456789abcdef0123456789abcdef01234567"
    attempts = [
        {"commit": sha, "dirty": False, "cpu": "AMD EPYC", "cpu_capability": "AVX2"},
        {"commit": "not a git checkout", "dirty": None, "cpu": "Xeon", "cpu_capability": "AVX512"},
    ]
    got = made_by({"provenance": attempts})
    assert got["commit"] == "0123456789ab+not a git checkout"
    assert got["cpu"] == "AMD EPYC (AVX2)+Xeon (AVX512)"
    assert made_by({}) == {"commit": "unrecorded", "cpu": "unrecorded"}
