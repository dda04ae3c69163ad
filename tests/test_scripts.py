"""The tests' script runner (``tests/scripts.py``): a script forked from the zygote gives what
``python <script>`` gives, checked against :func:`subprocess.run` itself."""

import os
import signal
import subprocess
import sys
import time

import pytest

from . import scripts
from .test_trainer import ROOT

PROBE = """
import atexit, os, random, subprocess, sys
import numpy as np
print("argv", sys.argv[1:], "path0", os.path.basename(sys.path[0]), "cwd", os.getcwd())
print("env", os.environ.get("ZYGOTE_PROBE"), "stdin", repr(sys.stdin.read()))
draws = [random.random(), np.random.rand()]
if sys.argv[1] == "return":  # torch's generator too (its import takes seconds: once)
    import torch

    draws.append(torch.rand(1).item())
print("draws", *draws, file=sys.stderr)
atexit.register(lambda: print("atexit ran"))
how = sys.argv[1]
if how == "raise":
    raise ValueError("raised here")
if how == "exit":
    sys.exit(3)
if how == "message":
    sys.exit("a message")
if how == "kill":
    sys.stdout.flush()
    os.kill(os.getpid(), 9)
if how == "leave":  # a process that outlives the script, holding its stdout
    subprocess.Popen([sys.executable, "-c", "import time; time.sleep(1); print('late')"])
if how == "thread":  # a thread that outlives the main one: joined before the atexit handlers
    import threading, time

    threading.Thread(target=lambda: (time.sleep(0.5), print("thread done"))).start()
if how == "unclosed":  # files left open (held to the end), flushed as the interpreter ends
    text = open("unclosed.txt", "w")
    text.write("text kept")
    data = open("unclosed.bin", "wb")
    data.write(b"bytes kept")
    sys.left_open = [text, data]
    sys.stdout = open(1, "w", closefd=False)  # buffered even under PYTHONUNBUFFERED
    print("unflushed", end="")
if how == "no_stdout":  # nothing to flush at the end: status 0
    sys.stdout.flush()
    sys.stdout = None
"""


def _probe(tmp_path):
    script = tmp_path / "sub" / "probe.py"
    script.parent.mkdir(exist_ok=True)
    script.write_text(PROBE)
    return script


def _forked(cmd, **kw):
    before = scripts.forked
    out = scripts.run(cmd, capture_output=True, text=True, **kw)
    assert scripts.forked == before + 1, "not forked"
    return out


HOW = ["return", "raise", "exit", "message", "kill", "leave", "thread", "unclosed", "no_stdout"]


@pytest.mark.parametrize("how", HOW)
def test_a_forked_script_gives_what_a_fresh_interpreter_gives(how, tmp_path):
    cmd = [sys.executable, str(_probe(tmp_path)), how, "x=1"]
    fresh = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    files = ("unclosed.txt", "unclosed.bin") if how == "unclosed" else ()
    left = {f: (tmp_path / f).read_bytes() for f in files}
    for f in left:
        (tmp_path / f).unlink()
    forked = _forked(cmd, cwd=tmp_path)
    assert (forked.returncode, forked.stdout) == (fresh.returncode, fresh.stdout)
    assert left == {f: (tmp_path / f).read_bytes() for f in left}
    fresh_err, forked_err = fresh.stderr.splitlines(), forked.stderr.splitlines()
    assert forked_err[1:] == fresh_err[1:]  # the same traceback or message
    # Each global generator seeded anew, as in a fresh interpreter: not the zygote's.
    again = _forked(cmd, cwd=tmp_path).stderr.splitlines()[0].split()
    draws = forked_err[0].split()
    assert draws[0] == again[0] == "draws" and len(draws) == (4 if how == "return" else 3)
    assert all(a != b for a, b in zip(draws[1:], again[1:], strict=True)), (draws, again)
    if how == "raise":
        assert "ValueError: raised here" in forked.stderr
    if how == "leave":
        assert forked.stdout.endswith("late\n")
    if how == "thread":  # after the thread, the atexit handler
        assert forked.stdout.endswith("thread done\natexit ran\n")
    if how == "unclosed":
        assert left == {"unclosed.txt": b"text kept", "unclosed.bin": b"bytes kept"}
        assert forked.stdout.endswith("unflushedatexit ran\n")
    if how == "no_stdout":
        assert forked.returncode == 0 and "atexit ran" not in forked.stdout


def test_what_a_fork_cannot_give_runs_fresh(tmp_path, monkeypatch):
    script = _probe(tmp_path)
    _forked([sys.executable, str(script), "plain"], cwd=tmp_path)  # the zygote is up
    before = scripts.forked
    relative = scripts.run(
        [sys.executable, "sub/probe.py", "plain"], capture_output=True, text=True, cwd=tmp_path
    )
    assert relative.returncode == 0 and "path0 sub" in relative.stdout
    missing = scripts.run([sys.executable, str(tmp_path / "nope.py")], capture_output=True)
    assert missing.returncode == 2
    monkeypatch.setenv("ZYGOTE_PROBE", "set")  # an environment the zygote lacks
    changed = scripts.run([sys.executable, str(script), "plain"], capture_output=True, text=True)
    assert "env set" in changed.stdout
    assert scripts.forked == before


def test_a_script_past_its_timeout_is_killed_and_the_zygote_goes_on(tmp_path):
    probe = [sys.executable, str(_probe(tmp_path)), "exit"]
    _forked(probe, cwd=tmp_path)  # the zygote is up: the timeout is the script's
    zygote = scripts._zygote[0].pid
    slow, pid = tmp_path / "slow.py", tmp_path / "pid"
    slow.write_text(f"import os, time\nopen({str(pid)!r}, 'w').write(str(os.getpid()))\n")
    slow.write_text(slow.read_text() + "print('started', flush=True)\ntime.sleep(60)\n")
    with pytest.raises(subprocess.TimeoutExpired) as timed_out:
        scripts.run([sys.executable, str(slow)], capture_output=True, timeout=3)
    assert timed_out.value.stdout == b"started\n"
    with pytest.raises(ProcessLookupError):  # killed, and reaped by the zygote
        os.kill(int(pid.read_text()), 0)
    done = _forked(probe, cwd=tmp_path)
    assert done.returncode == 3 and "atexit ran" in done.stdout
    assert scripts._zygote[0].pid == zygote


@pytest.mark.parametrize("fork", [True, False])
def test_a_started_script_is_killed_or_waited_for_as_popen_does(fork, tmp_path, monkeypatch):
    probe = [sys.executable, str(_probe(tmp_path)), "exit"]
    _forked(probe, cwd=tmp_path)  # the zygote is up
    zygote = scripts._zygote[0].pid
    if not fork:  # an environment the zygote lacks: subprocess.Popen itself
        monkeypatch.setenv("ZYGOTE_PROBE", "set")
    before = scripts.forked
    slow, pid = tmp_path / "slow.py", tmp_path / "pid"
    slow.write_text(
        "import os, sys, time\nopen(sys.argv[1], 'w').write(str(os.getpid()))\ntime.sleep(60)\n"
    )

    def running(proc):
        deadline = time.monotonic() + 60
        while not (pid.exists() and pid.read_text()) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert int(pid.read_text()) == proc.pid and proc.poll() is None
        pid.unlink()

    with scripts.started([sys.executable, str(slow), str(pid)], cwd=tmp_path) as proc:
        running(proc)
        proc.kill()
        assert proc.wait() == -signal.SIGKILL == proc.returncode
    with pytest.raises(ProcessLookupError):  # reaped
        os.kill(proc.pid, 0)
    with scripts.started([sys.executable, str(slow), str(pid)], cwd=tmp_path) as left:
        running(left)
        inside = scripts.forked
        assert scripts.run(probe, capture_output=True, cwd=tmp_path).returncode == 3
        assert scripts.forked == inside  # run fresh: the zygote serves the block's script
    assert left.returncode == -signal.SIGKILL  # the block's end killed it
    with pytest.raises(ValueError, match="in the block"):
        with scripts.started([sys.executable, str(slow), str(pid)], cwd=tmp_path) as failed:
            running(failed)
            raise ValueError("in the block")
    assert failed.returncode == -signal.SIGKILL
    with scripts.started(probe, cwd=tmp_path) as done:
        assert done.wait() == 3 == done.poll()
        done.kill()  # an ended script keeps its own status
        assert done.returncode == 3
    with scripts.started(probe) as here:  # cwd=None: the caller's
        assert here.wait() == 3
    assert scripts.forked == before + (5 if fork else 0)
    if fork:  # a zygote that dies mid-block: its script is killed all the same
        with pytest.raises(RuntimeError, match="zygote ended"):
            with scripts.started([sys.executable, str(slow), str(pid)], cwd=tmp_path) as orphan:
                running(orphan)
                scripts._zygote[0].kill()
                scripts._zygote[0].wait()
        deadline = time.monotonic() + 30
        while _runs(orphan.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _runs(orphan.pid), "the dead zygote's script still runs"
        assert scripts._zygote is None  # discarded: the next run starts another
        zygote = None
    monkeypatch.delenv("ZYGOTE_PROBE", raising=False)  # the zygote still forks
    assert _forked(probe, cwd=tmp_path).returncode == 3
    assert zygote is None or scripts._zygote[0].pid == zygote


def _runs(pid: int) -> bool:
    """Whether ``pid`` runs: not gone, and not a zombie that no one reaped yet."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def test_a_timeout_after_the_script_ended_is_a_timeout_at_once(tmp_path):
    """The script has ended, but a process it left holds its stdout past the timeout."""
    probe = [sys.executable, str(_probe(tmp_path)), "exit"]
    _forked(probe, cwd=tmp_path)
    zygote = scripts._zygote[0].pid
    leaves = tmp_path / "leaves.py"
    leaves.write_text("import subprocess\nsubprocess.Popen(['sleep', '10'])\nprint('left')\n")
    start = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired) as timed_out:
        scripts.run([sys.executable, str(leaves)], capture_output=True, timeout=3)
    assert time.monotonic() - start < 8 and timed_out.value.stdout == b"left\n"
    assert scripts._zygote[0].pid == zygote


def test_a_forked_training_run_equals_a_fresh_one_bitwise(tmp_path):
    small = ["cycles=2", "num_envs=4", "ppo.frames_per_cycle=256", "ppo.minibatch_size=128"]
    small += ["ppo.epochs=1", "eval_every=2", "eval_episodes=4", "progress=false", "logger=none"]
    script = str(ROOT / "examples" / "train.py")
    metrics = []
    for name in ("fresh", "forked"):
        cmd = [sys.executable, script, *small, f"hydra.run.dir={tmp_path / name}"]
        if name == "fresh":
            out = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
        else:
            out = _forked(cmd, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        metrics.append((tmp_path / name / "metrics.csv").read_text())
    fresh, forked = (m.splitlines() for m in metrics)
    header = fresh[0].split(",")
    wall = [i for i, h in enumerate(header) if h in ("wall_time", "fps") or h.startswith("time_")]
    strip = [[v for i, v in enumerate(r.split(",")) if i not in wall] for r in fresh]
    assert strip == [[v for i, v in enumerate(r.split(",")) if i not in wall] for r in forked]
    assert len(strip) == 3
