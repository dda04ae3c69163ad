"""The tests' script runner (``tests/scripts.py``): a script forked from the zygote gives what
``python <script>`` gives, checked against :func:`subprocess.run` itself."""

import subprocess
import sys

import pytest

from . import scripts
from .test_trainer import ROOT

PROBE = """
import atexit, os, sys
print("argv", sys.argv[1:], "path0", os.path.basename(sys.path[0]), "cwd", os.getcwd())
print("env", os.environ.get("ZYGOTE_PROBE"), "stdin", repr(sys.stdin.read()))
print("to stderr", file=sys.stderr)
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
"""


@pytest.mark.parametrize("how", ["return", "raise", "exit", "message", "kill"])
def test_a_forked_script_gives_what_a_fresh_interpreter_gives(how, tmp_path, monkeypatch):
    script = tmp_path / "sub" / "probe.py"
    script.parent.mkdir()
    script.write_text(PROBE)
    cmd = [sys.executable, str(script), how, "x=1"]
    fresh = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    forked = scripts.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert scripts._zygote is not None and scripts._zygote.poll() is None  # it was forked
    assert (forked.returncode, forked.stdout) == (fresh.returncode, fresh.stdout)
    assert forked.stderr.replace(str(scripts.ZYGOTE.parent), "") == fresh.stderr
    if how == "raise":
        assert "ValueError: raised here" in forked.stderr
    monkeypatch.setenv("ZYGOTE_PROBE", "set")  # an environment the zygote lacks: not forked
    pid = scripts._zygote.pid
    again = scripts.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    assert "env set" in again.stdout and scripts._zygote.pid == pid


def test_a_script_past_its_timeout_is_killed(tmp_path):
    script = tmp_path / "slow.py"
    script.write_text("import time\ntime.sleep(60)\n")
    with pytest.raises(subprocess.TimeoutExpired):
        scripts.run([sys.executable, str(script)], capture_output=True, timeout=1)
    done = scripts.run([sys.executable, "-c", "pass"], capture_output=True, check=True)
    assert done.returncode == 0


def test_a_forked_training_run_equals_a_fresh_one_bitwise(tmp_path):
    small = ["cycles=2", "num_envs=4", "ppo.frames_per_cycle=256", "ppo.minibatch_size=128"]
    small += ["ppo.epochs=1", "eval_every=2", "eval_episodes=4", "progress=false", "logger=none"]
    script = str(ROOT / "examples" / "train.py")
    metrics = []
    for runner, name in ((subprocess.run, "fresh"), (scripts.run, "forked")):
        cmd = [sys.executable, script, *small, f"hydra.run.dir={tmp_path / name}"]
        out = runner(cmd, capture_output=True, text=True, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        metrics.append((tmp_path / name / "metrics.csv").read_text())
    fresh, forked = (m.splitlines() for m in metrics)
    header = fresh[0].split(",")
    wall = [i for i, h in enumerate(header) if h in ("wall_time", "fps") or h.startswith("time_")]
    strip = [[v for i, v in enumerate(r.split(",")) if i not in wall] for r in fresh]
    assert strip == [[v for i, v in enumerate(r.split(",")) if i not in wall] for r in forked]
    assert len(strip) == 3
