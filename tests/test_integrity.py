"""A run is what it says it is: resume checks, a record no refused attempt touches, clear errors."""

import errno
import json
import os
import subprocess
import sys

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_varcur.records.files import RunDirError
from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.trainers import ConfigError, VarianceTrainer

from . import scripts
from .test_trainer import ATTEMPT_KEYS, ROOT, SMALL, comparable, make_cfg, same_numbers


@pytest.fixture
def no_envs(monkeypatch):
    """Fail the test if an env is built (errors must come before any work)."""
    import torchrl_varcur.trainers.engines as ppo_module

    def forbidden(*args, **kwargs):
        raise AssertionError("an env was built before the attempt was refused")

    monkeypatch.setattr(ppo_module, "make_transformed_env", forbidden)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A complete 2-cycle tv run, seed 2 (its record is copied for each test)."""
    run = tmp_path_factory.mktemp("finished") / "run"
    VarianceTrainer(make_cfg("variant=tv", "seed=2"), run).fit()
    return run


def copy_run(src, dst):
    subprocess.run(["cp", "-r", str(src), str(dst)], check=True)
    return dst


@pytest.mark.parametrize(
    ("overrides", "named"),
    [
        (["seed=7"], "seed: 2 -> 7"),
        (["variant=original"], "variant.name: 'tv' -> 'original'"),
        (["variant=evad"], "variant.signal: 'tv' -> 'ev'"),
        (["env=panda_push"], "env.name: 'PandaReachDense' -> 'PandaPushDense'"),
        (["ppo.lr=0.01"], "ppo.lr"),
    ],
)
def test_resume_refuses_a_config_that_changes_the_numbers(
    finished, tmp_path, overrides, named, no_envs
):
    run = copy_run(finished, tmp_path / "run")
    (run / "summary.json").unlink()  # half-finished: it has a checkpoint and can resume
    before = (run / "config.yaml").read_text()
    with pytest.raises(ConfigError, match="holds a run of another config") as info:
        VarianceTrainer(make_cfg("variant=tv", "seed=2", *overrides, "resume=true"), run)
    assert named in str(info.value)
    assert (run / "config.yaml").read_text() == before  # the record is untouched


def test_resume_accepts_keys_that_do_not_change_the_numbers(finished, tmp_path):
    run = copy_run(finished, tmp_path / "run")
    (run / "summary.json").unlink()
    trainer = VarianceTrainer(
        make_cfg(
            "variant=tv",
            "seed=2",
            "resume=true",
            "logger=none",
            "env.num_threads=2",
            "checkpoint_every=3",
        ),
        run,
    )
    assert trainer.run_state.status == "resume"


def test_a_complete_run_cannot_be_extended_and_is_not_rerun(finished, tmp_path, no_envs):
    run = copy_run(finished, tmp_path / "run")
    with pytest.raises(ConfigError, match="complete run of 2 cycles: it cannot be extended"):
        VarianceTrainer(make_cfg("variant=tv", "seed=2", "cycles=4", "resume=true"), run)


def test_resume_without_a_run_is_an_error(tmp_path, no_envs):
    with pytest.raises(ConfigError, match="holds no run"):
        VarianceTrainer(make_cfg("resume=true"), tmp_path / "mistyped")


def test_a_run_that_died_before_its_first_checkpoint_starts_again(finished, tmp_path):
    run = copy_run(finished, tmp_path / "run")
    for name in ("summary.json", "checkpoints/last.pt"):
        (run / name).unlink()  # config.yaml and metrics.csv remain, no checkpoint yet
    for resume in ("false", "true"):  # a plain re-run, or a sweep's (resume set)
        state = VarianceTrainer(make_cfg("variant=tv", "seed=2", f"resume={resume}"), run).run_state
        assert state.status == "fresh"
    with pytest.raises(ConfigError, match="seed: 2 -> 3"):
        VarianceTrainer(make_cfg("variant=tv", "seed=3"), run)  # another run's record
    summary = VarianceTrainer(make_cfg("variant=tv", "seed=2"), run).fit()
    assert summary == json.loads((finished / "summary.json").read_text()) | {
        k: summary[k] for k in ATTEMPT_KEYS
    }


def test_a_complete_run_without_its_checkpoint_is_still_complete(finished, tmp_path):
    # (docs/results keeps records without checkpoints: a re-run sweep skips them.)
    run = copy_run(finished, tmp_path / "run")
    (run / "checkpoints" / "last.pt").unlink()
    state = VarianceTrainer(make_cfg("variant=tv", "seed=2", "resume=true"), run).run_state
    assert state.status == "complete"


def test_cycles_may_change_only_before_either_end(finished, tmp_path, no_envs):
    run = copy_run(finished, tmp_path / "run")
    (run / "summary.json").unlink()  # checkpointed at its last cycle, summary lost
    with pytest.raises(ConfigError, match="cycles=3 cannot change it there"):
        VarianceTrainer(make_cfg("variant=tv", "seed=2", "cycles=3", "resume=true"), run)


def test_a_moved_run_logs_into_its_own_directory(finished, tmp_path):
    run = copy_run(finished, tmp_path / "run")
    (run / "summary.json").unlink()
    source_logs = sorted((finished / "logs").rglob("*.csv"))
    before = {p: p.read_text() for p in source_logs}
    state = VarianceTrainer(make_cfg("variant=tv", "seed=2", "resume=true"), run)
    state.run_state.checkpoint["cycle"] = 1  # as if killed after cycle 1: one to redo
    state._restore(state.run_state.checkpoint)
    state.logger = state.make_logger(state.run_state.checkpoint)
    state.record_row({"cycle": 1, "frames": 512, "cycle_reward": -1.0})
    assert {p: p.read_text() for p in source_logs} == before
    assert any((run / "logs").rglob("cycle_reward.csv"))


def test_a_fresh_run_into_another_runs_record_is_refused(finished, tmp_path, no_envs):
    run = copy_run(finished, tmp_path / "run")
    with pytest.raises(ConfigError, match="already holds a run"):
        VarianceTrainer(make_cfg("variant=original"), run)


@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_a_corrupt_checkpoint_is_named_before_any_env(finished, tmp_path, damage, no_envs):
    run = copy_run(finished, tmp_path / "run")
    (run / "summary.json").unlink()
    ckpt = run / "checkpoints" / "last.pt"
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 3] if damage == "truncate" else b"not a checkpoint")
    with pytest.raises(ConfigError, match=f"corrupt or truncated checkpoint {ckpt}"):
        VarianceTrainer(make_cfg("variant=tv", "seed=2", "resume=true"), run)


def _train(*args, cwd):
    return scripts.run(
        [sys.executable, str(ROOT / "examples" / "train.py"), *SMALL, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


def test_a_refused_attempt_leaves_the_record_and_hydra_files_as_they_were(tmp_path):
    run = tmp_path / "run"
    first = _train("variant=tv", "seed=2", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    record = {p: (run / p).read_bytes() for p in ("config.yaml", "summary.json", "metrics.csv")}
    overrides = OmegaConf.load(run / ".hydra" / "overrides.yaml")
    refused = _train(
        "variant=evad", "seed=5", "env=panda_push", f"hydra.run.dir={run}", cwd=tmp_path
    )
    assert refused.returncode == 2
    assert "already holds a run" in refused.stdout + refused.stderr
    assert not (run / "error.txt").exists()
    assert {p: (run / p).read_bytes() for p in record} == record
    assert OmegaConf.load(run / ".hydra" / "overrides.yaml") == overrides
    assert OmegaConf.load(run / ".hydra" / "config.yaml").variant.name == "tv"


def test_resume_at_a_path_trains_there_and_keeps_hydra_files_there(tmp_path):
    run = tmp_path / "run"
    first = _train("variant=noise", "cycles=3", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-2000:]
    overrides = list(OmegaConf.load(run / "config.yaml").overrides)
    rows = (run / "metrics.csv").read_text().splitlines()
    (run / "summary.json").unlink()  # as if killed after its last checkpoint
    resumed = _train("variant=noise", "cycles=3", f"resume={run}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert (run / "summary.json").is_file()
    assert (run / "metrics.csv").read_text().splitlines() == rows
    assert not (tmp_path / "outputs").exists()  # Hydra's own files went to the run too
    assert f"resume={run}" in OmegaConf.load(run / ".hydra" / "overrides.yaml")
    # The record keeps the run's own job overrides, not the resuming attempt's.
    assert list(OmegaConf.load(run / "config.yaml").overrides) == overrides


def test_a_killed_run_s_logger_files_hold_each_step_once(tmp_path):
    # Killed after logging cycle 3 but before its checkpoint (checkpoint_every=2): the
    # resumed run redoes cycle 3; TorchRL's append-only CSV files must not show it twice.
    overrides = ["variant=tv", "cycles=4", "checkpoint_every=2", "eval_every=2"]
    reference = VarianceTrainer(make_cfg(*overrides), tmp_path / "ref")
    reference.fit()
    killed = VarianceTrainer(make_cfg(*overrides), tmp_path / "run")
    record_row = killed.record_row

    def crash_after_cycle_3(row):
        record_row(row)
        if row["cycle"] == 2:
            raise KeyboardInterrupt

    killed.record_row = crash_after_cycle_3  # the run's: one seed's attributes are its run's
    with pytest.raises(KeyboardInterrupt):
        killed.fit()
    VarianceTrainer(make_cfg(*overrides, "resume=true"), tmp_path / "run").fit()
    for ref_file in (tmp_path / "ref" / "logs").rglob("scalars/*.csv"):
        if ref_file.stem in ("wall_time", "fps") or ref_file.stem.startswith("time_"):
            continue
        ours = tmp_path / "run" / ref_file.relative_to(tmp_path / "ref")
        steps = [line.split(",")[0] for line in ours.read_text().splitlines()]
        assert len(steps) == len(set(steps)), ours
        assert ours.read_text() == ref_file.read_text(), ours
    for a, b in zip(
        comparable(killed_rows := read_metrics(tmp_path / "run" / "metrics.csv")),
        comparable(read_metrics(tmp_path / "ref" / "metrics.csv")),
        strict=True,
    ):
        same_numbers(a, b)
    assert len(killed_rows) == 4


def test_run_files_have_the_usual_mode(tmp_path):
    VarianceTrainer(make_cfg(), tmp_path).fit()
    umask = os.umask(0)
    os.umask(umask)
    for name in ("config.yaml", "summary.json", "metrics.csv", "checkpoints/last.pt"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


def test_a_full_disk_names_the_file_and_the_cause(tmp_path, monkeypatch):
    import torchrl_varcur.records.files as checkpoint

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    trainer = VarianceTrainer(make_cfg(), tmp_path)
    monkeypatch.setattr(checkpoint.os, "replace", full)
    with pytest.raises(RunDirError, match=r"cannot write .*config.yaml: No space left on device"):
        trainer.fit()


def test_clipping_per_network_keeps_the_as_run_form_inert(tmp_path):
    # One norm over policy, critic and EV network would let the EV network's gradient
    # rescale the policy's; clipped per network, as-run evad trains like as-run original.
    runs = {}
    for variant in ("original", "evad"):
        trainer = VarianceTrainer(
            make_cfg(f"variant={variant}", "form=thesis_as_run", "ppo.max_grad_norm=0.05"),
            tmp_path / variant,
        )
        trainer.fit()
        runs[variant] = trainer
    for a, b in zip(
        runs["original"].actor.parameters(), runs["evad"].actor.parameters(), strict=True
    ):
        assert torch.equal(a, b)
    for a, b in zip(
        runs["original"].critic.parameters(), runs["evad"].critic.parameters(), strict=True
    ):
        assert torch.equal(a, b)


def test_evaluate_refuses_unknown_options_and_records_what_it_evaluated(finished, tmp_path):
    ckpt = finished / "checkpoints" / "last.pt"
    script = str(ROOT / "examples" / "evaluate.py")
    out = scripts.run(
        [sys.executable, script, f"checkpoint={ckpt}", "env=panda_push"],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "unknown option(s) ['env']" in out.stderr
    out = scripts.run(
        [sys.executable, script, "checkpoint=/nonexistent/last.pt", "video=ep.avi"],
        capture_output=True,
        text=True,
    )  # the video name is refused before the checkpoint is even read
    assert out.returncode != 0 and "video must end in .gif or .mp4" in out.stderr
    from torchrl_varcur.trainers.evaluation import evaluate_checkpoint

    result = evaluate_checkpoint(ckpt, episodes=2)
    assert (result["env"], result["variant"], result["form"], result["run_seed"]) == (
        "PandaReachDense",
        "tv",
        "effective",
        2,
    )


def test_analyze_refuses_a_missing_sweep_dir_without_creating_it(tmp_path):
    missing = tmp_path / "nope"
    out = scripts.run(
        [sys.executable, str(ROOT / "examples" / "analyze.py"), f"sweep_dir={missing}"],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "no sweep directory" in out.stderr
    assert not missing.exists()


def test_corrupt_summary_and_changed_variants_are_reported_as_such(finished, tmp_path):
    from torchrl_varcur.analysis import collect_runs

    sweep = tmp_path / "sweep"
    sweep.mkdir()
    copy_run(finished, sweep / "a")
    corrupt = copy_run(finished, sweep / "b")
    (corrupt / "summary.json").write_text('{"complete": tr')
    VarianceTrainer(make_cfg("variant=tv", "variant.variance_coeff=0.3"), sweep / "c").fit()
    runs = collect_runs(sweep)[0].set_index("run_dir")
    assert runs.loc["a", "status"] == "complete" and runs.loc["a", "variant"] == "tv"
    assert runs.loc["b", "status"] == "corrupt"
    assert runs.loc["b", "error"].startswith(f"corrupt: {corrupt / 'summary.json'}")
    assert runs.loc["c", "variant"] == "tv[variance_coeff=0.3]"


def test_reading_one_variant_and_two_runs_per_group(tmp_path):
    import pandas as pd

    from torchrl_varcur.analysis import levene, one_way_anova, reading

    one = pd.DataFrame({"env": "E", "variant": "tv", "best_reward": [1.0, 2.0, 3.0]})
    anova = pd.DataFrame(
        [
            {
                "env": "E",
                "metric": "best_reward",
                **one_way_anova(one, "best_reward"),
                "levene_p": float("nan"),
            }
        ]
    )
    runs = pd.DataFrame({"status": ["complete"] * 3})
    text = " ".join(reading({"runs": runs, "anova": anova}))
    assert "one variant only" in text and "no variation" not in text
    two = pd.DataFrame({"variant": ["a", "a", "b", "b"], "best_reward": [0.0, 1.0, 0.0, 10.0]})
    assert pd.isna(levene(two, "best_reward"))  # 2 runs per group: not a test of variances


def test_missing_terminated_flags_are_an_error(tmp_path):
    from torchrl_varcur.objectives import ClipPPOVarianceLoss

    from .test_loss import make_actor_critic, make_rollout

    actor, critic = make_actor_critic()
    loss = ClipPPOVarianceLoss.from_variant("tv", actor, critic)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    td = make_rollout(actor).exclude(("next", "terminated"))
    with pytest.raises(KeyError, match="terminated"):
        loss.value_estimator(td)


def test_a_schedulers_signal_mid_checkpoint_is_handled_once_the_file_is_complete(tmp_path):
    # Slurm's warning (USR2, through submitit: checkpoint, requeue, exit) that lands inside
    # torch.save used to break the file being written ("unexpected pos") and fail the job;
    # the handler now runs once the checkpoint is in place
    import os
    import signal

    import torch

    from torchrl_varcur.records.files import atomic_torch_save

    path = tmp_path / "last.pt"
    seen = []

    def handler(signum, frame):
        seen.append((signum, path.exists()))
        raise SystemExit(3)  # as submitit's handler exits after requeueing

    class ArrivesMidWrite:  # pickled inside torch.save: the signal comes during the write
        def __reduce__(self):
            os.kill(os.getpid(), signal.SIGUSR2)
            return (int, (7,))

    previous = signal.signal(signal.SIGUSR2, handler)
    try:
        with pytest.raises(SystemExit):
            atomic_torch_save({"weights": torch.zeros(10_000), "mid": ArrivesMidWrite()}, path)
    finally:
        signal.signal(signal.SIGUSR2, previous)
    assert seen == [(signal.SIGUSR2, True)]  # once, after the file was in place
    state = torch.load(path, weights_only=False)
    assert state["mid"] == 7 and torch.equal(state["weights"], torch.zeros(10_000))
    assert signal.getsignal(signal.SIGUSR2) is previous
