"""The README's Slurm sweep against a real scheduler: a run cut by Slurm's time limit is
requeued by submitit and resumes to the numbers of an uninterrupted run.

Needs a running Slurm cluster: ``.ci/slurm-up`` starts a single-node one, and ``.ci/run``
runs it before the tests. Without one the test says why and skips.

Timing: Slurm's controller sends the ``--signal`` warning at its first periodic check (every
30 s) once the time left is within the signal delay plus that period. With
``timeout_min=1`` a delay of 40 s could therefore signal a job in its first second, before
submitit has installed its handler; the job then died instead of being requeued, and with
no accounting database (no ``sacct``) submitit's launcher waited for it indefinitely. With
15 s the warning comes 15-45 s into an attempt.

Our launcher holds the warning and the trainer handles it at the start of the next cycle
(``tests/test_signals.py``): unheld, one that landed inside OmegaConf was turned from
submitit's exit into an ``UnboundLocalError`` and this test failed in CI.
"""

import getpass
import shutil
import subprocess
import sys
import threading

import pytest
from hydra import compose, initialize_config_dir

from torchrl_varcur.records.metrics import read_metrics
from torchrl_varcur.trainers import VarianceTrainer

from .test_trainer import ROOT, comparable, same_numbers

RUN = [
    "variant=tv",
    "seed=0",
    "cycles=800",
    "num_envs=4",
    "ppo.frames_per_cycle=256",
    "ppo.minibatch_size=64",
    "ppo.epochs=1",
    "eval_every=50",
    "eval_episodes=4",
    "checkpoint_every=1",
    "progress=false",
    "logger=none",
]


def _slurm_up() -> str | None:
    """None if a Slurm node is idle, else why not."""
    if shutil.which("sinfo") is None:
        return "no Slurm here (sinfo not found): run .ci/slurm-up"
    out = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True)
    state = out.stdout.split()[0] if out.returncode == 0 and out.stdout.split() else None
    if state not in ("idle", "mix"):
        return f"no idle Slurm node (sinfo: {out.stdout.strip() or out.stderr.strip()})"
    return None


def _release_requeued(stop: threading.Event) -> None:
    # Slurm holds a requeued job for about two minutes (reason BeginTime); start it now.
    while not stop.wait(1.0):
        out = subprocess.run(
            ["squeue", "-h", "-t", "PD", "-o", "%i %r"], capture_output=True, text=True
        )
        for line in out.stdout.splitlines():
            job, _, reason = line.partition(" ")
            if reason.strip() == "BeginTime":
                subprocess.run(["scontrol", "update", f"jobid={job}", "StartTime=now"])


def test_a_run_cut_twice_by_slurm_resumes_to_the_same_numbers(tmp_path):
    why = _slurm_up()
    if why is not None:
        pytest.skip(why)
    sweep = tmp_path / "sweep"
    stop = threading.Event()
    releaser = threading.Thread(target=_release_requeued, args=(stop,), daemon=True)
    releaser.start()
    log = tmp_path / "sweep.log"
    try:
        with open(log, "w") as out:
            # The sweep runs in Slurm's job on one core while the reference trains here on the
            # other (the uninterrupted run its numbers must equal): no core waits.
            sweep_run = subprocess.Popen(
                [
                    sys.executable,
                    str(ROOT / "examples" / "train.py"),
                    "-m",
                    "hydra/launcher=slurm",
                    "hydra.launcher.partition=debug",
                    "hydra.launcher.cpus_per_task=1",
                    "hydra.launcher.mem_gb=2",
                    "hydra.launcher.timeout_min=1",
                    # Slurm sends the warning at its first 30 s check once the time left is
                    # within delay + 30 s: with 15 s, between 15 and 45 s into an attempt,
                    # never before submitit's handler exists. ~100 s of training is then cut
                    # at least twice and, on an idle machine, at most about ten times. On a
                    # loaded one each ~30 s attempt spends ~17 s starting (imports, compose,
                    # envs) and trains ~13 s: beside a study's two processes, 2026-12-23, the
                    # run had 795 of its 800 cycles when its 41st cut exhausted a cap of 40.
                    # The cap is 100 (only a slow machine reaches it), and the 1800 s wait
                    # below bounds the test.
                    "hydra.launcher.signal_delay_s=15",
                    "hydra.launcher.max_num_timeout=100",
                    *RUN,
                    f"hydra.sweep.dir={sweep}",
                ],
                stdout=out,
                stderr=subprocess.STDOUT,
                cwd=tmp_path,
            )
            try:
                with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
                    cfg = compose("config", overrides=RUN)
                reference = VarianceTrainer(cfg, tmp_path / "reference")
                reference.fit()
                returncode = sweep_run.wait(timeout=1800)
            except subprocess.TimeoutExpired:
                pytest.fail("the Slurm sweep did not finish in 1800 s:\n" + log.read_text()[-4000:])
            finally:
                if sweep_run.poll() is None:  # the reference failed or the sweep hung:
                    sweep_run.kill()  # stop the launcher and the job it submitted
                    sweep_run.wait()
                    subprocess.run(["scancel", "--partition=debug", f"--user={getpass.getuser()}"])
    finally:
        stop.set()
        releaser.join()
    assert returncode == 0, log.read_text()[-4000:]
    (run_dir,) = [p.parent for p in sweep.glob("*/summary.json")]
    job_log = (run_dir / "train.log").read_text()  # submitit's own messages, through Hydra
    assert job_log.count("Requeued job") >= 2, job_log[-3000:]
    rows = read_metrics(run_dir / "metrics.csv")
    assert len(rows) == 800
    for a, b in zip(comparable(rows), comparable(reference.metrics.rows), strict=True):
        same_numbers(a, b)
    assert job_log.count("resumed") >= 2
