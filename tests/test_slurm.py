"""The README's Slurm sweep against a real scheduler: a run cut twice by Slurm's warning
signal is requeued by submitit each time and resumes to the numbers of an uninterrupted run.

Needs a running Slurm cluster: ``.ci/slurm-up`` starts a single-node one, and ``.ci/run``
runs it before the tests. Without one the test says why and skips.

The cuts: Slurm sends a job its warning (``#SBATCH --signal=USR2@<signal_delay_s>``, which
the test checks in the job's script) at its time limit; here Slurm sends the same signal to
the same job steps when the run has trained 30 % and then 65 % of its cycles
(``scancel --signal=USR2``, as submitit's own ``SlurmJob._interrupt(timeout=True)`` simulates a
time-out for testing). A cut by the time limit itself comes 15-45 s into an attempt
(the controller checks every 30 s), so a run long enough to be cut twice on a fast machine
was cut up to 45 times on this loaded 2-core VM (each attempt spending ~17 s starting):
about 23 minutes. Cut where the run is, the test took about three minutes beside a study
on this VM. What it no longer shows is Slurm's controller sending the warning at the time
limit: the script's ``--signal`` line is checked instead.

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

CYCLES = 200
RUN = [
    "variant=tv",
    "seed=0",
    f"cycles={CYCLES}",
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


def _rows(path) -> int:
    try:
        return max(path.read_text().count("\n") - 1, 0)  # less the header
    except FileNotFoundError:
        return 0


def _cut_at(sweep, fractions, cut, stop: threading.Event) -> None:
    # Send Slurm's warning to the sweep's job once its run has this many metrics rows: the
    # trainer is then running (submitit's handler and our hold are in place), and a resumed
    # attempt starts below the next mark (it keeps the rows of its last checkpoint only). The
    # job is the one submitit names (.submitit/<job id>), signalled only while running; a
    # failed scancel (a busy controller) is tried again.
    marks = [round(f * CYCLES) for f in fractions]
    while marks and not stop.wait(0.2):
        found = list(sweep.glob("*/metrics.csv"))
        jobs = [p.name for p in sweep.glob(".submitit/*") if p.name.isdigit()]
        if not found or len(jobs) != 1 or _rows(found[0]) < marks[0]:
            continue
        state = subprocess.run(
            ["squeue", "-h", "-j", jobs[0], "-o", "%t"], capture_output=True, text=True
        )
        if state.stdout.strip() != "R":
            continue
        sent = subprocess.run(["scancel", "--signal=USR2", jobs[0]], capture_output=True)
        if sent.returncode == 0:
            cut.append(marks.pop(0))


def test_a_run_cut_twice_by_slurm_resumes_to_the_same_numbers(tmp_path):
    why = _slurm_up()
    if why is not None:
        pytest.skip(why)
    sweep = tmp_path / "sweep"
    stop = threading.Event()
    releaser = threading.Thread(target=_release_requeued, args=(stop,), daemon=True)
    releaser.start()
    cuts: list[int] = []
    cutter = threading.Thread(target=_cut_at, args=(sweep, (0.3, 0.65), cuts, stop), daemon=True)
    cutter.start()
    log = tmp_path / "sweep.log"
    try:
        with open(log, "w") as out:
            # The sweep runs in Slurm's job while the reference trains here (the uninterrupted
            # run its numbers must equal).
            sweep_run = subprocess.Popen(
                [
                    sys.executable,
                    str(ROOT / "examples" / "train.py"),
                    "-m",
                    "hydra/launcher=slurm",
                    "hydra.launcher.partition=debug",
                    "hydra.launcher.cpus_per_task=1",
                    "hydra.launcher.mem_gb=2",
                    # The cuts are the test's (above); no time limit is reached. With 10 min,
                    # submitit's "guaranteed" walltime, min(0.8 x 600 s, 600 s - 600 s), is 0,
                    # so it takes each warning for a time-out, as at a real time limit (with
                    # 11-49 min it would take these early ones for preemptions): asserted below.
                    "hydra.launcher.timeout_min=10",
                    "hydra.launcher.signal_delay_s=15",
                    "hydra.launcher.max_num_timeout=5",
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
                returncode = sweep_run.wait(timeout=900)
            except subprocess.TimeoutExpired:
                pytest.fail("the Slurm sweep did not finish in 900 s:\n" + log.read_text()[-4000:])
            finally:
                if sweep_run.poll() is None:  # the reference failed or the sweep hung:
                    sweep_run.kill()  # stop the launcher and the job it submitted
                    sweep_run.wait()
                    subprocess.run(["scancel", "--partition=debug", f"--user={getpass.getuser()}"])
    finally:
        stop.set()
        releaser.join()
        cutter.join()
    assert returncode == 0, log.read_text()[-4000:]
    assert cuts == [60, 130], cuts
    (script,) = sweep.glob(".submitit/*/*_submission.sh")
    assert "#SBATCH --signal=USR2@15" in script.read_text()  # the time limit's warning
    (run_dir,) = [p.parent for p in sweep.glob("*/summary.json")]
    job_log = (run_dir / "train.log").read_text()  # submitit's own messages, through Hydra
    assert job_log.count("Requeued job") == 2, job_log[-3000:]
    assert job_log.count("this job is timed-out") == 2, job_log[-3000:]
    assert job_log.count("resumed") >= 2, job_log[-3000:]
    rows = read_metrics(run_dir / "metrics.csv")
    assert len(rows) == CYCLES
    for a, b in zip(comparable(rows), comparable(reference.metrics.rows), strict=True):
        same_numbers(a, b)
