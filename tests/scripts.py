"""``run``: :func:`subprocess.run` for ``[sys.executable, <script>.py, ...]``, the script forked
from a Python that has its imports done (``tests/zygote.py``, one per test process), so that
a test that runs ``examples/train.py`` to see a refusal or a sweep does not wait 6-10 s for
torch, tensordict and torchrl to import.

What the script gets is what ``python <script>`` gives it: argv, ``sys.path[0]``, cwd, the
environment, stdin from ``/dev/null``, fresh global random states, its stdout and stderr
read to their end (every process that holds them done, as :func:`subprocess.run` waits),
the exit code, a traceback from the script's frame, atexit. What differs: the modules are
already imported (so an import-time failure or warning of the script's own imports is not
seen: a script whose imports the tests must see runs fresh), the string hash seed is the
zygote's for every child (two forked runs cannot show a set-order dependence), and the
script ends without the interpreter's last teardown (after its threads, its atexit handlers
and the flushing of files it left open: ``tests/zygote.py``'s ``_exit``), so that a finalizer
that runs only when the modules are torn down does not run, and its peak resident memory
(``ru_maxrss``) starts at the zygote's, imports included: a test of a script's memory runs it
fresh. Where
the environment differs from the zygote's in anything but pytest's own variables (an import
may read it), for a relative or missing script path or a missing ``cwd``, and for any other
command or option, it is :func:`subprocess.run` itself. A timeout or an interrupt kills the
script, as :func:`subprocess.run` kills its child.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import pathlib
import select
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time

ZYGOTE = pathlib.Path(__file__).with_name("zygote.py")
_lock = threading.Lock()
#: The thread inside a :func:`started` block (the zygote serves it alone meanwhile).
_holder: int | None = None
_zygote: tuple[subprocess.Popen, socket.socket, dict] | None = None
#: How many runs were forked (the tests of the runner check that theirs were).
forked = 0


def _comparable(env) -> dict:
    return {k: v for k, v in env.items() if not k.startswith("PYTEST_")}


def _start() -> tuple[subprocess.Popen, socket.socket, dict]:
    global _zygote
    if _zygote is not None and _zygote[0].poll() is not None:
        _zygote[1].close()  # a zygote that died: its socket
        _zygote = None
    if _zygote is None:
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
        _stop(zygote, sock)  # at the socket's end it kills and reaps a child still running
        _zygote = None


def _forkable(cmd, capture_output, cwd, kw) -> bool:
    if kw or not capture_output or len(cmd) < 2 or cmd[0] != sys.executable:
        return False
    if _holder == threading.get_ident():
        return False  # a run inside a started() block: the zygote is serving that one
    script = pathlib.Path(cmd[1])
    if not (script.is_absolute() and script.suffix == ".py" and script.is_file()):
        return False
    if cwd is not None and not pathlib.Path(cwd).is_dir():
        return False  # subprocess.run's own error, in the caller
    return _zygote is None or _comparable(_zygote[2]) == _comparable(os.environ)


def _collect(sock: socket.socket, output: dict, ended: dict, timeout: float | None) -> None:
    """Read the child's stdout and stderr to their end and its ``returncode`` from the zygote
    (into ``ended``); ``TimeoutError`` past ``timeout`` seconds."""
    deadline = None if timeout is None else time.monotonic() + timeout
    with selectors.DefaultSelector() as waiting:
        for fd in (*output, sock):
            waiting.register(fd, selectors.EVENT_READ)
        while waiting.get_map():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise TimeoutError
            for key, _ in waiting.select(left):
                if key.fileobj is sock:
                    reply = _reply(sock)
                    if "returncode" in reply:
                        ended["returncode"] = reply["returncode"]
                        waiting.unregister(sock)
                elif data := os.read(key.fd, 1 << 16):
                    output[key.fd].append(data)
                else:
                    waiting.unregister(key.fd)


def _reply(sock: socket.socket) -> dict:
    reply = sock.recv(1 << 16)
    if not reply:
        raise RuntimeError("the tests' zygote ended mid-request")
    return json.loads(reply)


def _kill(sock: socket.socket) -> int:
    """Have the zygote kill the child of a request left unanswered (as subprocess.run kills
    its child) and take its last reply, the child's ``returncode`` (a child that had ended
    gives its own); a zygote that does not give it is discarded."""
    try:
        sock.send(json.dumps({"kill": True}).encode())
        deadline = time.monotonic() + 30  # a zygote still importing forks, then kills
        reply = {}
        while "returncode" not in reply:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([sock], [], [], left)[0]:
                raise TimeoutError
            reply = _reply(sock)
    except BaseException:
        _discard()
        raise
    return reply["returncode"]


def _send(sock: socket.socket, cmd, cwd, stdout: int, stderr: int) -> None:
    """Ask the zygote to run ``cmd`` in ``cwd`` (the caller's if None) with this environment,
    ``stdout`` and ``stderr`` its output; a zygote that may have half received it is
    discarded."""
    cwd = str(pathlib.Path(cwd or os.getcwd()).resolve())
    request = {"argv": [str(c) for c in cmd], "cwd": cwd, "env": dict(os.environ)}
    try:
        socket.send_fds(sock, [json.dumps(request).encode()], [stdout, stderr])
    except BaseException:
        _discard()  # what it received, if anything, is not known
        raise


def run(cmd, *, capture_output=False, text=False, cwd=None, timeout=None, check=False, **kw):
    """:func:`subprocess.run` (``capture_output``, ``text``, ``cwd``, ``timeout``, ``check``),
    the script forked from the zygote where that gives what a fresh interpreter would."""
    global forked
    if not _forkable(cmd, capture_output, cwd, kw):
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
    with _lock:
        _, sock, _ = _start()
        (out_r, out_w), (err_r, err_w) = os.pipe(), os.pipe()
        output = {out_r: [], err_r: []}
        try:
            try:
                _send(sock, cmd, cwd, out_w, err_w)
            finally:
                os.close(out_w)
                os.close(err_w)
            ended = {}
            try:
                _collect(sock, output, ended, timeout)
            except BaseException as err:
                if "returncode" not in ended:  # else only what it left holds the pipes
                    _kill(sock)
                if isinstance(err, TimeoutError):
                    stdout, stderr = (b"".join(output[fd]) for fd in (out_r, err_r))
                    raise subprocess.TimeoutExpired(cmd, timeout, stdout, stderr) from None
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
    done = subprocess.CompletedProcess(cmd, ended["returncode"], stdout, stderr)
    if check:
        done.check_returncode()
    return done


class _Forked:
    """The part of :class:`subprocess.Popen` a test that kills a script uses: ``pid``,
    ``poll``, ``wait``, ``kill`` and ``returncode``, for a child of the zygote (which reaps
    it, so its ``kill`` goes through the zygote: never to a reused pid)."""

    def __init__(self, sock: socket.socket, pid: int):
        self.sock, self.pid, self.returncode = sock, pid, None
        try:  # for a kill without the zygote: the process itself, never a reused pid
            self.pidfd = os.pidfd_open(pid)
        except ProcessLookupError:  # ended and reaped already: its returncode is on its way
            self.pidfd = None

    def _take(self, timeout: float | None) -> None:
        if self.returncode is None and select.select([self.sock], [], [], timeout)[0]:
            self.returncode = _reply(self.sock)["returncode"]

    def poll(self) -> int | None:
        self._take(0)
        return self.returncode

    def wait(self) -> int:
        self._take(None)
        return self.returncode

    def kill(self) -> None:
        if self.returncode is not None:
            return
        if self.sock.fileno() < 0:  # the zygote is gone (an earlier kill found it so)
            self._sigkill()
            return
        try:
            if self.poll() is None:
                self.returncode = _kill(self.sock)
        except (OSError, RuntimeError, TimeoutError):
            # The zygote died or did not answer: the child, if it still runs, is killed
            # through its pidfd.
            self._sigkill()
            _discard()
            raise

    def _sigkill(self) -> None:
        if self.pidfd is not None:
            with contextlib.suppress(ProcessLookupError):
                signal.pidfd_send_signal(self.pidfd, signal.SIGKILL)

    def close(self) -> None:
        if self.pidfd is not None:
            os.close(self.pidfd)
            self.pidfd = None


@contextlib.contextmanager
def started(cmd, *, cwd=None):
    """``subprocess.Popen(cmd, stdout=DEVNULL, stderr=DEVNULL, cwd=cwd)``, the script forked
    from the zygote where :func:`run` would fork it (its stdin is ``/dev/null`` then, and
    ``wait`` takes no timeout); yields the process (``pid``, ``poll``, ``wait``, ``kill``),
    killed and reaped when the block ends. A :func:`run` or :func:`started` inside the block
    runs fresh in the block's thread; another thread's waits for the block's end."""
    global forked, _holder
    if not _forkable(cmd, True, cwd, {}):
        with subprocess.Popen(
            cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=cwd
        ) as proc:
            try:
                yield proc
            finally:
                proc.kill()
        return
    with _lock:
        _, sock, _ = _start()
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            _send(sock, cmd, cwd, null, null)
        finally:
            os.close(null)
        try:
            pid = _reply(sock)["pid"]
        except BaseException:
            _discard()
            raise
        forked += 1
        proc, _holder = _Forked(sock, pid), threading.get_ident()
        try:
            yield proc
        finally:
            _holder = None
            try:
                proc.kill()
            finally:
                proc.close()
