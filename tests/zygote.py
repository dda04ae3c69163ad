"""A Python that has imported torch, tensordict, torchrl, Hydra and this package once, and
forks a child for each script the tests run (``tests/scripts.py`` is its client): the child
runs ``python <script> <args>`` from ``runpy``, as the interpreter would, without the 6-10 s
of imports each fresh interpreter pays.

The protocol is one JSON line per request on stdin (``argv``, ``cwd``, ``env``, ``stdout``,
``stderr``: the files the child writes to) and two JSON lines per request on stdout: the
child's ``pid`` when it has started, its ``returncode`` (as :mod:`subprocess` gives it: the
negative signal number if a signal ended it) when it has ended. It forks only while it is
the one thread that runs Python and no intra-op pool has started (nothing runs a parallel
op before the fork), so that the child holds no lock another thread took.
"""

import json
import os
import runpy
import sys


def _child(request: dict) -> None:
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    null = os.open(os.devnull, os.O_RDONLY)
    out = os.open(request["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    err = os.open(request["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    for fd, target in ((null, 0), (out, 1), (err, 2)):
        os.dup2(fd, target)
        os.close(fd)
    script, *args = request["argv"][1:]
    sys.argv = [script, *args]
    sys.path[0] = os.path.dirname(os.path.abspath(script))  # as `python <script>` sets it
    # SystemExit leaves from here: the interpreter exits with its code, running the atexit
    # handlers, as at the end of `python <script>`; an exception is reported from the
    # script's frame on, as there.
    try:
        runpy.run_path(script, run_name="__main__")
    except Exception as err:
        tb = err.__traceback__
        while tb is not None and tb.tb_frame.f_code.co_filename != script:
            tb = tb.tb_next
        tb = tb or err.__traceback__
        sys.excepthook(type(err), err.with_traceback(tb), tb)
        sys.exit(1)


def serve() -> int | None:
    """Answer requests until stdin closes; in a child, return to exit as its script did."""
    import hydra  # noqa: F401
    import tensordict  # noqa: F401
    import torch  # noqa: F401
    import torchrl  # noqa: F401

    import torchrl_varcur.analysis.report  # noqa: F401
    import torchrl_varcur.trainers  # noqa: F401
    import torchrl_varcur.trainers.evaluation  # noqa: F401

    reply = sys.stdout
    sys.stdout = sys.stderr  # nothing else reaches the protocol's pipe
    for line in sys.stdin:
        request = json.loads(line)
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # fd 1 becomes the child's stdout file: the pipe is not held here
            sys.stdout = reply
            _child(request)
            return None
        print(json.dumps({"pid": pid}), file=reply, flush=True)
        _, status = os.waitpid(pid, 0)
        print(json.dumps({"returncode": os.waitstatus_to_exitcode(status)}), file=reply, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(serve())
