"""A Python that has imported torch, tensordict, torchrl, Hydra and this package once, and
forks a child for each script the tests run (``tests/scripts.py`` is its client): the child
runs ``python <script> <args>`` from ``runpy``, as the interpreter would, without the 6-10 s
of imports each fresh interpreter pays, and ends as it would, without the 1.5 s of teardown
(:func:`_exit`).

The protocol runs over a ``SOCK_SEQPACKET`` Unix socket (its file descriptor is the one
argument): a request is one JSON packet (``argv``, ``cwd``, ``env``) carrying the write ends
of two pipes, which become the child's stdout and stderr (the client reads them to their
end, as :func:`subprocess.run` does); the replies are two packets, the child's ``pid`` when
it has started and its ``returncode`` (as :mod:`subprocess` gives it: the negative signal
number if a signal ended it) when it has ended. A ``kill`` packet while a child runs kills
it (the zygote, which reaps it, can do that without hitting a reused pid); one between
requests is dropped. An empty packet (the client gone) ends it. It forks only while it is
the one thread that runs Python and no intra-op pool has started (nothing runs a parallel
op before the fork), so that the child holds no lock another thread took.
"""

import io
import json
import os
import runpy
import select
import signal
import socket
import sys
import threading


def _child(request: dict, stdout: int, stderr: int) -> None:
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    null = os.open(os.devnull, os.O_RDONLY)
    for fd, target in ((null, 0), (stdout, 1), (stderr, 2)):
        os.dup2(fd, target)
        os.close(fd)
    # stdout is line-buffered only on a terminal, as a fresh interpreter's (the zygote's own
    # may be one: pytest -s).
    sys.stdout.reconfigure(line_buffering=os.isatty(1))
    # What a fresh interpreter would not share with its siblings: the global generators,
    # seeded from entropy at start (Python's random reseeds itself in a fork), and the start
    # directory.
    import multiprocessing.process

    import numpy as np
    import torch

    np.random.seed()  # noqa: NPY002 (the legacy global state, reseeded as at start)
    torch.seed()
    multiprocessing.process.ORIGINAL_DIR = os.getcwd()
    script, *args = request["argv"][1:]
    sys.argv = [script, *args]
    sys.path[0] = os.path.dirname(os.path.realpath(script))  # as `python <script>` sets it
    # An exception is reported from the script's frame on, as `python <script>` reports it
    # (a KeyboardInterrupt, with the frames above it too, takes the interpreter's own exit).
    try:
        runpy.run_path(script, run_name="__main__")
        code = 0
    except SystemExit as done:
        code = done.code
    except Exception as err:
        tb = err.__traceback__
        while tb is not None and tb.tb_frame.f_code.co_filename != script:
            tb = tb.tb_next
        tb = tb or err.__traceback__
        sys.excepthook(type(err), err.with_traceback(tb), tb)
        code = 1
    _exit(code)


def _exit(code) -> None:
    """End the child as the interpreter ends at a script's end or ``SystemExit(code)``: a
    message code printed (status 1), the non-daemon threads joined, the atexit handlers run
    (the zygote's imports' too, as ``logging.shutdown``), the files of ``open()``'s own types
    that were left open flushed, ``sys.stdout`` and ``sys.stderr`` last (status 120 if that
    fails). Then ``os._exit``, without the rest of the teardown (the modules' and their
    objects', which takes 1.5-1.7 s a child here with torch loaded): no other finalizer runs,
    such as a gzip file's close or a ``NamedTemporaryFile``'s deletion."""
    import atexit
    import gc
    import traceback

    if code is None:
        code = 0
    elif not isinstance(code, int):
        if sys.stderr is None:  # the interpreter writes to the C stderr then
            os.write(2, f"{code}\n".encode())
        else:
            print(code, file=sys.stderr)
        code = 1
    threading._shutdown()  # what Py_FinalizeEx does first, then the atexit handlers
    atexit._run_exitfuncs()
    # A file the script left open is flushed when the teardown frees it.
    streams = [s for s in (sys.stdout, sys.stderr) if s is not None]
    std = {id(x) for s in streams for x in (s, getattr(s, "buffer", None))}
    for stream in gc.get_objects():
        if type(stream) in _WRITERS and id(stream) not in std:
            try:
                if not stream.closed:
                    stream.flush()
            except (OSError, ValueError):
                pass  # as in the teardown: a failed flush does not change the status
    # As Py_FinalizeEx flushes them: a closed or missing one is skipped; a failure gives
    # status 120, stdout's reported as an unraisable exception.
    for stream in (sys.stdout, sys.stderr):
        if stream is None or getattr(stream, "closed", False):
            continue
        try:
            stream.flush()
        except Exception as err:
            if stream is sys.stdout and sys.stderr is not None:
                try:
                    print(f"Exception ignored in: {stream!r}", file=sys.stderr)
                    traceback.print_exception(err, file=sys.stderr)
                except Exception:
                    pass
            code = 120
    os._exit(code & 0xFF)


_WRITERS = (io.TextIOWrapper, io.BufferedWriter, io.BufferedRandom)


def serve(sock: socket.socket) -> int | None:
    """Answer requests until the client goes; a child ends as its script did (:func:`_exit`)."""
    # What the scripts import, once: the training stack, and the analysis (pandas, scipy,
    # statsmodels, matplotlib's Agg; about 2 s a run otherwise).
    import hydra  # noqa: F401
    import matplotlib.backends.backend_agg  # noqa: F401
    import tensordict  # noqa: F401
    import torch  # noqa: F401
    import torchrl  # noqa: F401

    import torchrl_varcur.analysis.report  # noqa: F401
    import torchrl_varcur.analysis.study_report  # noqa: F401
    import torchrl_varcur.trainers  # noqa: F401
    import torchrl_varcur.trainers.evaluation  # noqa: F401

    while True:
        message, fds, _, _ = socket.recv_fds(sock, 1 << 20, 2)
        if not message:
            return 0
        request = json.loads(message)
        if "argv" not in request:  # a kill that came after its child had ended
            continue
        if threading.active_count() != 1:
            raise RuntimeError(f"{threading.active_count()} threads: a fork could deadlock")
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            sock.close()
            _child(request, *fds)  # exits (os._exit), or raises a KeyboardInterrupt
            return None
        for fd in fds:
            os.close(fd)
        sock.send(json.dumps({"pid": pid}).encode())
        ended, gone = os.pidfd_open(pid), False
        while not gone and ended not in select.select([sock, ended], [], [])[0]:
            gone = not sock.recv(1 << 16)  # a kill, or the client gone (its child too)
            os.kill(pid, signal.SIGKILL)  # not reaped yet: the pid is still the child's
        os.close(ended)
        _, status = os.waitpid(pid, 0)
        if gone:
            return 0
        sock.send(json.dumps({"returncode": os.waitstatus_to_exitcode(status)}).encode())


if __name__ == "__main__":
    sys.exit(serve(socket.socket(fileno=int(sys.argv[1]))))
