"""The second fault probe (issue 20, items 3-12): each case as a careless or unlucky user
met it, and what the app must do instead."""

import importlib.util
import json
import os
import pathlib

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_varcur.analysis.collect import collect_runs
from torchrl_varcur.records.files import RunDirError, check_writable
from torchrl_varcur.trainers import ConfigError, NonFiniteError, VarianceTrainer
from torchrl_varcur.trainers.cli import quote_path_overrides, unwritable_output
from torchrl_varcur.trainers.engines import seed_run_dir

from . import scripts
from .test_integrity import _train
from .test_trainer import ROOT, make_cfg


@pytest.fixture(scope="module")
def pack_job(tmp_path_factory):
    """A complete pack of seeds 0-1 in a single (non-sweep) job directory, through the app."""
    job = tmp_path_factory.mktemp("pack") / "job"
    out = _train("variant=tv", "seed=0", "seeds=2", f"hydra.run.dir={job}", cwd=job.parent)
    assert out.returncode == 0, out.stderr[-2000:]
    return job


def _hydra_files(job):
    return {p.name: p.read_bytes() for p in (job / ".hydra").glob("*.yaml")} | {
        "train.log": (job / "train.log").read_bytes()
    }


def test_3_resuming_a_pack_as_a_single_run_is_refused_and_keeps_its_files(pack_job):
    before = _hydra_files(pack_job)
    out = _train("variant=tv", "seed=0", "resume=true", f"hydra.run.dir={pack_job}", cwd=pack_job)
    assert out.returncode == 2
    assert "holds a pack of seeds (seed=0, seed=1)" in out.stdout + out.stderr
    after = _hydra_files(pack_job)
    assert after.keys() == before.keys()  # nothing deleted
    for name in ("config.yaml", "overrides.yaml"):  # restored from the pack's own record
        assert OmegaConf.load(pack_job / ".hydra" / name) == OmegaConf.create(before[name].decode())


def test_4_a_single_run_and_a_pack_never_share_a_directory(pack_job, tmp_path):
    with pytest.raises(ConfigError, match="holds a pack of seeds"):
        VarianceTrainer(make_cfg("variant=tv"), pack_job)  # a fresh single run into a pack
    single = tmp_path / "single"
    VarianceTrainer(make_cfg("variant=tv"), single).fit()
    with pytest.raises(ConfigError, match="holds a single run"):
        VarianceTrainer(make_cfg("variant=tv", "seeds=2"), single)
    with pytest.raises(ConfigError, match="holds a single run"):
        VarianceTrainer(make_cfg("variant=tv", "seeds=2", "resume=true"), single)
    assert not list(single.glob("seed=*"))


def test_5_a_corrupt_config_yaml_is_one_clean_refusal(tmp_path):
    run = tmp_path / "run"
    first = _train("variant=tv", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    (run / "summary.json").unlink()
    (run / "config.yaml").write_text("variant: [unclosed\n")
    out = _train("variant=tv", "resume=true", f"hydra.run.dir={run}", cwd=tmp_path)
    assert out.returncode == 2
    assert "corrupt" in out.stdout + out.stderr
    assert "Traceback" not in out.stderr


def test_6_a_read_only_run_directory_is_named_before_hydra_logs(tmp_path, monkeypatch):
    # (Root writes anywhere, so the check is exercised with os.access answering as for a
    # user without write permission.)
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if pathlib.Path(p) == ro else real(p, mode)
    )
    problem = unwritable_output(["variant=tv", f"hydra.run.dir={ro}"])
    assert problem.startswith(f"cannot write {ro}")
    assert unwritable_output([f"resume={ro}"]).startswith(f"cannot write {ro}")
    # A new run directory under a read-only parent: Hydra could not create it either.
    assert f"{ro} is not writable" in unwritable_output([f"hydra.run.dir={ro}/new/run"])
    assert unwritable_output(["resume=true", f"hydra.run.dir={tmp_path}"]) is None


def test_7_run_directories_named_key_value_can_be_resumed(tmp_path):
    assert quote_path_overrides(["x.py", "resume=a/seed=3", "seed=3", "resume='b=c'"]) == [
        "x.py",
        "resume='a/seed=3'",
        "seed=3",
        "resume='b=c'",
    ]
    run = tmp_path / "seed=2,variant=tv"  # a sweep job's directory name
    first = _train("variant=tv", "seed=2", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    (run / "summary.json").unlink()  # as if killed after its last checkpoint
    resumed = _train("variant=tv", "seed=2", f"resume={run}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads((run / "summary.json").read_text())["complete"]


def test_8_evaluate_checks_its_outputs_before_the_rollout(tmp_path):
    import sys

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(RunDirError, match="is not a directory"):
        check_writable(blocker / "result.json")
    with pytest.raises(RunDirError, match="is a directory"):
        check_writable(tmp_path)
    check_writable(tmp_path / "new" / "deeper" / "result.json")  # created on writing
    script = str(ROOT / "examples" / "evaluate.py")
    for key in ("out", "video"):
        target = blocker / ("ep.gif" if key == "video" else "r.json")
        # A checkpoint that does not exist: the output is checked before it is even read.
        out = scripts.run(
            [sys.executable, script, "checkpoint=/nonexistent/last.pt", f"{key}={target}"],
            capture_output=True,
            text=True,
        )
        assert out.returncode != 0 and f"cannot write {target}" in out.stderr, out.stderr


def test_11_a_refusal_keeps_the_user_s_directory_and_hydra_yaml_says_the_run_s_overrides(
    tmp_path,
):
    empty = tmp_path / "mine"
    empty.mkdir()
    out = _train("resume=true", f"hydra.run.dir={empty}", cwd=tmp_path)
    assert out.returncode == 2 and "nothing to resume" in out.stdout + out.stderr
    assert empty.is_dir() and not (empty / ".hydra").exists()
    run = tmp_path / "run"
    assert _train("variant=tv", "seed=2", f"hydra.run.dir={run}", cwd=tmp_path).returncode == 0
    hydra_files = {p.name: p.read_text() for p in (run / ".hydra").glob("*.yaml")}
    refused = _train("variant=evad", "seed=5", f"hydra.run.dir={run}", cwd=tmp_path)
    assert refused.returncode == 2
    # All of Hydra's files as the run's attempt wrote them: overrides, choices, job name.
    assert {p.name: p.read_text() for p in (run / ".hydra").glob("*.yaml")} == hydra_files
    assert OmegaConf.load(run / ".hydra" / "hydra.yaml").hydra.runtime.choices.variant == "tv"


def test_12_a_diverging_run_says_so(tmp_path):
    summary = VarianceTrainer(make_cfg("ppo.lr=1000", "cycles=2"), tmp_path / "lib").fit()
    assert summary["warnings"] and "diverging" in summary["warnings"][0]
    runs, _ = collect_runs(tmp_path / "lib")
    assert "diverging" in runs.warning.iloc[0]
    # Through the app: the run is complete, and the exit status says it diverged, every time.
    run = tmp_path / "app"
    for again in ([], ["resume=true"]):  # the run, then a re-run finding it complete
        out = _train("ppo.lr=1000", f"hydra.run.dir={run}", *again, cwd=tmp_path)
        assert out.returncode == 1 and "diverged" in out.stdout + out.stderr
    assert json.loads((run / "summary.json").read_text())["complete"]


def test_12_a_stopped_seed_fails_the_pack_now_and_on_every_rerun(tmp_path):
    pack = VarianceTrainer(make_cfg("variant=tv", "seed=0", "seeds=2", "cycles=3"), tmp_path)
    step = pack._loss_step

    def poisoned(params, batch):
        terms = step(params, batch)
        if pack.cycle == 1:
            terms.set("loss_critic", terms.get("loss_critic") * torch.tensor([1.0, float("nan")]))
        return terms

    pack.engine._loss_step = poisoned
    pack.fit()
    summary = json.loads((seed_run_dir(tmp_path, 1) / "summary.json").read_text())
    assert summary["complete"] is False and "cycle 1: non-finite" in summary["stopped"]
    spec = importlib.util.spec_from_file_location("train_app", ROOT / "examples" / "train.py")
    app = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(app)
    with pytest.raises(SystemExit) as exit_info:
        app._stopped(pack, multirun=False)
    assert exit_info.value.code == 1
    with pytest.raises(NonFiniteError, match="seed 1: cycle 1"):
        app._stopped(pack, multirun=True)  # a sweep's job fails; Hydra goes on
    again = VarianceTrainer(
        make_cfg("variant=tv", "seed=0", "seeds=2", "cycles=3", "resume=true"), tmp_path
    )
    assert again.run_state.status == "complete"
    assert list(again.stopped_seeds) == [1]  # a re-run still knows
    runs, _ = collect_runs(tmp_path)
    status = dict(zip(runs.seed.astype(int), runs.status, strict=True))
    assert status == {0: "complete", 1: "failed"}
