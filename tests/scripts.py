"""``run``: :func:`subprocess.run` for ``[sys.executable, <script>.py, ...]``, the script forked
from a Python that has its imports done (``tests/zygote.py``, one per test process), so that
a test that runs ``examples/train.py`` to see a refusal or a sweep does not wait 6-10 s for
torch, tensordict and torchrl to import. What the script sees is what ``python <script>``
gives it (argv, ``sys.path[0]``, cwd, the environment, stdin from ``/dev/null``, its own
stdout and stderr, the exit code, atexit), except the modules already imported: where the
environment differs from the zygote's in anything but pytest's own variables (an import may
read it), and for any other command or option, it is :func:`subprocess.run` itself.
"""

from __future__ import annotations

import atexit
import json
import os
import pathlib
import select
import signal
import subprocess
import sys
import tempfile
import threading

ZYGOTE = pathlib.Path(__file__).with_name("zygote.py")
_lock = threading.Lock()
_zygote: subprocess.Popen | None = None
_zygote_env: dict | None = None


def _comparable(env) -> dict:
    return {k: v for k, v in env.items() if not k.startswith("PYTEST_")}


def _start() -> subprocess.Popen:
    global _zygote, _zygote_env
    if _zygote is None or _zygote.poll() is not None:
        _zygote_env = dict(os.environ)
        _zygote = subprocess.Popen(
            [sys.executable, str(ZYGOTE)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        atexit.register(_stop, _zygote)
    return _zygote


def _stop(zygote: subprocess.Popen) -> None:
    zygote.stdin.close()  # its end of requests: it exits
    try:
        zygote.wait(10)
    except subprocess.TimeoutExpired:
        zygote.kill()
        zygote.wait()
    zygote.stdout.close()


def _reply(zygote: subprocess.Popen, timeout: float | None) -> dict:
    ready, _, _ = select.select([zygote.stdout], [], [], timeout)
    if not ready:
        raise TimeoutError
    line = zygote.stdout.readline()
    if not line:
        raise RuntimeError(f"the tests' zygote ended (returncode {zygote.poll()})")
    return json.loads(line)


def run(cmd, *, capture_output=False, text=False, cwd=None, timeout=None, check=False, **kw):
    """:func:`subprocess.run` (``capture_output``, ``text``, ``cwd``, ``timeout``, ``check``),
    the script forked from the zygote where that gives what a fresh interpreter would."""
    forkable = (
        not kw
        and capture_output
        and len(cmd) >= 2
        and cmd[0] == sys.executable
        and str(cmd[1]).endswith(".py")
        and (_zygote_env is None or _comparable(_zygote_env) == _comparable(os.environ))
    )
    if not forkable:
        return subprocess.run(
            cmd,
            capture_output=capture_output,
            text=text,
            cwd=cwd,
            timeout=timeout,
            check=check,
            **kw,
        )
    cmd = [str(c) for c in cmd]
    with _lock, tempfile.TemporaryDirectory(prefix="zygote-") as tmp:
        zygote = _start()
        out, err = pathlib.Path(tmp, "stdout"), pathlib.Path(tmp, "stderr")
        request = {
            "argv": cmd,
            "cwd": str(pathlib.Path(cwd or os.getcwd()).resolve()),
            "env": dict(os.environ),
            "stdout": str(out),
            "stderr": str(err),
        }
        zygote.stdin.write(json.dumps(request) + "\n")
        zygote.stdin.flush()
        pid = _reply(zygote, 60)["pid"]
        try:
            returncode = _reply(zygote, timeout)["returncode"]
        except TimeoutError:
            os.kill(pid, signal.SIGKILL)
            _reply(zygote, None)
            raise subprocess.TimeoutExpired(cmd, timeout) from None
        stdout, stderr = out.read_bytes(), err.read_bytes()
    if text:  # as subprocess's text mode reads them: universal newlines
        stdout, stderr = (
            b.decode().replace("\r\n", "\n").replace("\r", "\n") for b in (stdout, stderr)
        )
    done = subprocess.CompletedProcess(cmd, returncode, stdout, stderr)
    if check:
        done.check_returncode()
    return done
