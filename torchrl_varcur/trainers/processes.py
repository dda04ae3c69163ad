"""A pack of seeds split over processes (``seeds=K processes=P``).

A pack's seeds share nothing but their process: a packed seed's numbers do not depend on the
other seeds of its pack (tested bitwise), so the K seeds can train as P smaller packs, one
process each, with the same numbers. What that buys is the second core: in one process the
policy, the transforms, the collector and the update run on one thread while the physics
threads wait for them; P processes keep every core busy (``examples/benchmark_train.py
--processes``).

:func:`pack_parts` splits the seeds (contiguous parts, sizes differing by at most one);
:func:`run_parts` runs a function on each part in its own process and gathers the results.
Each part keeps its own checkpoint (``checkpoints/pack-<first>-<last>.pt``) and its seeds
their own records, so a killed job resumes part by part, and one part's failure leaves the
others' runs finished and recorded.

The processes come from the ``forkserver`` start method where the platform has it (a clean,
single-threaded server that has imported torch once, so each part starts in about the time
of a fork), else ``spawn``. A part's log records go through a queue to the caller's
handlers (Hydra's console and ``train.log``). A part ignores ``SIGUSR1`` and ``SIGUSR2`` (a
scheduler's requeue signals are the caller's to handle: it stops its parts, whose last
checkpoints stay) and stops (``SIGTERM``) when the caller is gone, killed or not: it
watches a pipe only the caller writes to.

The caller's main module must be importable without side effects (the ``if __name__ ==
"__main__":`` idiom, as ``examples/train.py`` has): ``spawn`` and ``forkserver`` import it in
each part's process.
"""

from __future__ import annotations

import logging
import logging.handlers
import multiprocessing
import os
import signal
import threading
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import wait

log = logging.getLogger(__name__)

#: Modules the forkserver imports once, before forking the parts.
PRELOAD = ["torchrl_varcur.trainers.trainer"]


def pack_parts(seeds: Sequence[int], processes: int) -> list[list[int]]:
    """``seeds`` in ``processes`` contiguous parts, in order, the first ones one seed larger
    when the split is uneven (``numpy.array_split``'s rule): 10 seeds in 3 -> 4, 3, 3."""
    seeds = list(seeds)
    if not 1 <= processes <= len(seeds):
        raise ValueError(f"cannot split {len(seeds)} seeds into {processes} processes")
    size, extra = divmod(len(seeds), processes)
    parts, start = [], 0
    for p in range(processes):
        end = start + size + (p < extra)
        parts.append(seeds[start:end])
        start = end
    return parts


def _context():
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(PRELOAD)
    return ctx


def _stop_with_caller(caller) -> None:
    # The caller holds the only write end of ``caller``: its end of file means the caller
    # is gone (exited or killed), and this part stops too (SIGTERM: its last checkpoint
    # stays). Not the forkserver's own liveness pipe: the server outlives its caller while
    # any part runs, since every part holds that pipe's write end.
    def watch():
        try:
            caller.recv_bytes()
        except (EOFError, OSError):
            pass
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="caller-watch", daemon=True).start()


def _part_main(function, args, results, caller, log_queue, level) -> None:
    _stop_with_caller(caller)
    for name in ("SIGUSR1", "SIGUSR2"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(log_queue)]
    root.setLevel(level)
    try:
        outcome = ("ok", function(*args))
    except BaseException as err:  # every failure goes back to the caller, named
        text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
        outcome = ("error", err, text)
    try:
        results.send(outcome)  # pickled first: nothing is sent if that fails
    except Exception as err:  # a result or an exception that does not pickle: its text
        what = outcome[1] if outcome[0] == "error" else err
        text = outcome[2] if outcome[0] == "error" else ""
        results.send(("error", RuntimeError(f"{type(what).__name__}: {what}"), text))


class PartError(RuntimeError):
    """A part's process ended without a result (killed, or it crashed outside Python)."""


def run_parts(function: Callable, args_per_part: Sequence[tuple]) -> list:
    """``function(*args)`` for each entry of ``args_per_part``, each in its own process,
    all at once; returns the results in order once every process has ended.

    If a part raised, its exception is raised (the first failed part's, in order; its
    traceback text as a note), after every other part has finished: their results are
    lost to the caller but not their side effects (the runs they recorded). A part that
    dies without a result raises :class:`PartError` naming its exit code. If the caller is
    interrupted (an exception, ``KeyboardInterrupt``, ``SystemExit``), the parts still
    running are terminated before it propagates.
    """
    ctx = _context()
    log_queue = ctx.Queue()
    listener = logging.handlers.QueueListener(
        log_queue, *logging.getLogger().handlers, respect_handler_level=True
    )
    level = logging.getLogger().getEffectiveLevel()
    procs, pipes, lifelines = [], [], []
    listener.start()
    try:
        for args in args_per_part:
            receive, send = ctx.Pipe(duplex=False)
            watched, lifeline = ctx.Pipe(duplex=False)
            proc = ctx.Process(
                target=_part_main,
                args=(function, tuple(args), send, watched, log_queue, level),
            )
            proc.start()
            send.close()  # the child's end: EOF here once the child has gone
            watched.close()  # the child's end: EOF there once this process has gone
            procs.append(proc)
            pipes.append(receive)
            lifelines.append(lifeline)
        outcomes = _gather(procs, pipes)
    except BaseException:
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        for proc in procs:
            proc.join()
        raise
    finally:
        for lifeline in lifelines:
            lifeline.close()
        listener.stop()
        log_queue.close()
        log_queue.join_thread()
    for k, outcome in enumerate(outcomes):
        if outcome is None:
            raise PartError(
                f"part {k} of {len(procs)} (process {procs[k].pid}) ended without a result, "
                f"exit code {procs[k].exitcode}"
            )
        if outcome[0] == "error":
            err = outcome[1]
            if hasattr(err, "add_note"):  # Python >= 3.11
                err.add_note(f"raised in part {k} of {len(procs)}:\n{outcome[2]}")
            raise err
    return [outcome[1] for outcome in outcomes]


def _gather(procs, pipes) -> list:
    outcomes: list = [None] * len(procs)
    open_pipes = dict(enumerate(pipes))
    while open_pipes:
        for conn in wait(list(open_pipes.values())):
            k = next(i for i, c in open_pipes.items() if c is conn)
            try:
                outcomes[k] = conn.recv()
            except EOFError:  # the process ended without sending
                pass
            conn.close()
            del open_pipes[k]
    for proc in procs:
        proc.join()
    return outcomes


__all__ = ["PRELOAD", "PartError", "pack_parts", "run_parts"]
