"""``run``: :func:`subprocess.run` for ``[sys.executable, <script>.py, ...]``, the script forked
from a Python that has its imports done (``tests/zygote.py``, one per test process), so that
a test that runs ``examples/train.py`` to see a refusal or a sweep does not wait 6-10 s for
torch, tensordict and torchrl to import.

What the script gets is what ``python <script>`` gives it: argv, ``sys.path[0]``, cwd, the
environment, stdin from ``/dev/null``, fresh global random states, its stdout and stderr
read to their end (every process that holds them done, as :func:`subprocess.run` waits),
the exit code, a traceback from the script's frame, atexit. What differs: the modules are
already imported (so an import-time failure or warning of the script's own imports is not
seen: a script whose imports the tests must see runs fresh), and the string hash seed is
the zygote's for every child (two forked runs cannot show a set-order dependence). Where
the environment differs from the zygote's in anything but pytest's own variables (an import
may read it), for a relative or missing script path, and for any other command or option,
it is :func:`subprocess.run` itself.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import pathlib
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time

ZYGOTE = pathlib.Path(__file__).with_name("zygote.py")
_lock = threading.Lock()
_zygote: tuple[subprocess.Popen, socket.socket, dict] | None = None
#: How many runs were forked (the tests of the runner check that theirs were).
forked = 0


def _comparable(env) -> dict:
    return {k: v for k, v in env.items() if not k.startswith("PYTEST_")}


def _start() -> tuple[subprocess.Popen, socket.socket, dict]:
    global _zygote
    if _zygote is None or _zygote[0].poll() is not None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        zygote = subprocess.Popen(
            [sys.executable, str(ZYGOTE), str(theirs.fileno())],
            pass_fds=(theirs.fileno(),),
            stdin=subprocess.DEVNULL,
        )
        theirs.close()
        _zygote = (zygote, ours, dict(os.environ))
        atexit.register(_stop, zygote, ours)
    return _zygote


def _stop(zygote: subprocess.Popen, sock: socket.socket) -> None:
    sock.close()  # its end of requests: it exits
    try:
        zygote.wait(10)
    except subprocess.TimeoutExpired:
        zygote.kill()
        zygote.wait()


def _discard() -> None:
    """Stop the zygote: a request left half answered would answer the next one."""
    global _zygote
    if _zygote is not None:
        zygote, sock, _ = _zygote
        zygote.kill()
        _stop(zygote, sock)
        _zygote = None


def _forkable(cmd, capture_output, kw) -> bool:
    if kw or not capture_output or len(cmd) < 2 or cmd[0] != sys.executable:
        return False
    script = pathlib.Path(cmd[1])
    if not (script.is_absolute() and script.suffix == ".py" and script.is_file()):
        return False
    return _zygote is None or _comparable(_zygote[2]) == _comparable(os.environ)


def run(cmd, *, capture_output=False, text=False, cwd=None, timeout=None, check=False, **kw):
    """:func:`subprocess.run` (``capture_output``, ``text``, ``cwd``, ``timeout``, ``check``),
    the script forked from the zygote where that gives what a fresh interpreter would."""
    global forked
    if not _forkable(cmd, capture_output, kw):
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
    request = {"argv": cmd, "cwd": str(pathlib.Path(cwd or os.getcwd()).resolve())}
    request["env"] = dict(os.environ)
    with _lock:
        _, sock, _ = _start()
        (out_r, out_w), (err_r, err_w) = os.pipe(), os.pipe()
        try:
            socket.send_fds(sock, [json.dumps(request).encode()], [out_w, err_w])
        finally:
            os.close(out_w)
            os.close(err_w)
        output, pid, returncode = {out_r: [], err_r: []}, None, None
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            with selectors.DefaultSelector() as waiting:
                for fd in (out_r, err_r, sock):
                    waiting.register(fd, selectors.EVENT_READ)
                while waiting.get_map():
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        raise TimeoutError
                    for key, _ in waiting.select(left):
                        if key.fileobj is sock:
                            reply = sock.recv(1 << 16)
                            if not reply:
                                raise RuntimeError("the tests' zygote ended mid-request")
                            reply = json.loads(reply)
                            pid = reply.get("pid", pid)
                            if "returncode" in reply:
                                returncode = reply["returncode"]
                                waiting.unregister(sock)
                        elif data := os.read(key.fd, 1 << 16):
                            output[key.fd].append(data)
                        else:
                            waiting.unregister(key.fd)
        except BaseException as err:
            if pid is not None and returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)  # as subprocess.run kills its child
            _discard()
            if isinstance(err, TimeoutError):
                raise subprocess.TimeoutExpired(cmd, timeout) from None
            raise
        finally:
            os.close(out_r)
            os.close(err_r)
        forked += 1
    stdout, stderr = (b"".join(output[fd]) for fd in (out_r, err_r))
    if text:  # as subprocess's text mode reads them: universal newlines
        stdout, stderr = (
            b.decode().replace("\r\n", "\n").replace("\r", "\n") for b in (stdout, stderr)
        )
    done = subprocess.CompletedProcess(cmd, returncode, stdout, stderr)
    if check:
        done.check_returncode()
    return done
