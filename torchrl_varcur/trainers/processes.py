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

The server starts once per calling process: the parts see the environment variables it
had then, not the caller's at each start. The caller's main module must be importable
without side effects (the ``if __name__ ==
"__main__":`` idiom, as ``examples/train.py`` has): ``spawn`` and ``forkserver`` import it in
each part's process.
"""

from __future__ import annotations

import logging
import logging.handlers
import multiprocessing
import os
import pickle
import queue
import signal
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import wait

log = logging.getLogger(__name__)

#: Modules the forkserver imports once, before forking the parts: the trainer, and the
#: matplotlib that draws each seed's learning curve at its end (0.8 s to import here, paid
#: once per server rather than once per part).
PRELOAD = ["torchrl_varcur.trainers.trainer", "matplotlib.backends.backend_agg"]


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


#: A scheduler's requeue signals: the caller's to handle, never a part's or the server's.
SCHEDULER_SIGNALS = tuple(getattr(signal, n) for n in ("SIGUSR1", "SIGUSR2") if hasattr(signal, n))


def _context():
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(PRELOAD)
        # The server starts with the scheduler's signals blocked, and so do the parts it
        # forks: Slurm's --signal reaches every process of the step, and a server killed by
        # one would report its parts dead while they train on. Blocked, not ignored, here:
        # one that arrives meanwhile reaches the caller once the mask is restored.
        main = threading.current_thread() is threading.main_thread()
        if main and SCHEDULER_SIGNALS:
            from multiprocessing import forkserver  # Unix only

            old = signal.pthread_sigmask(signal.SIG_BLOCK, SCHEDULER_SIGNALS)
            try:
                forkserver.ensure_running()
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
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


def _exit_on_term(signum, frame) -> None:
    # SIGTERM (the caller stopping its parts, or gone): leave through SystemExit, so that the
    # log queue's feeder thread flushes whole records and atomic writes finish or roll back.
    raise SystemExit(128 + signum)


def _part_main(function, args, results, caller, log_queue, level) -> None:
    for signum in SCHEDULER_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_term)
    _stop_with_caller(caller)
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(log_queue)]
    root.setLevel(level)
    try:
        outcome = ("ok", function(*args))
    except BaseException as err:  # every failure goes back to the caller, named
        text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
        outcome = ("error", err, text)
    try:
        # What the caller will unpickle: an exception that pickles but cannot be rebuilt
        # (an __init__ of other arguments) would fail there, so the round trip is tried here.
        payload = pickle.dumps(outcome)
        pickle.loads(payload)
    except Exception as err:  # a result or an exception that does not travel: its text
        what = outcome[1] if outcome[0] == "error" else err
        text = outcome[2] if outcome[0] == "error" else ""
        payload = pickle.dumps(("error", RuntimeError(f"{type(what).__name__}: {what}"), text))
    results.send_bytes(payload)


class _LogRelay:
    """One part's log records, handled by the caller's loggers (``logging``'s multiprocessing
    recipe) on a daemon thread that :meth:`stop` leaves behind if its part died mid-record.
    Each part has its own queue: a part killed while writing one (holding the queue's lock,
    or halfway through a record) can tear only its own stream, not stall the others'."""

    def __init__(self, log_queue):
        self.queue = log_queue
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run, name="part-logs", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while True:
            try:
                record = self.queue.get(timeout=0.1)
            except queue.Empty:
                if self.done.is_set():
                    return
                continue
            except (EOFError, OSError, ValueError):  # the queue closed, or a torn record
                return
            except Exception:  # a record that cannot be rebuilt here: skip it, go on
                continue
            try:
                logger = logging.getLogger(record.name)
                if logger.isEnabledFor(record.levelno):
                    logger.handle(record)
            except Exception:  # a failing handler loses this record, not the relay
                continue

    def stop(self, timeout: float) -> None:
        self.done.set()
        self.thread.join(timeout)


class PartError(RuntimeError):
    """A part's process ended without a result (killed, or it crashed outside Python)."""


def run_parts(function: Callable, args_per_part: Sequence[tuple]) -> list:
    """``function(*args)`` for each entry of ``args_per_part``, each in its own process,
    all at once; returns the results in order once every process has ended.

    If a part raised, its exception is raised (the first failed part's, in order; its
    traceback text as a note), after every other part has finished: their results are
    lost to the caller but not their side effects (the runs they recorded). An exception
    that cannot travel between processes arrives as a ``RuntimeError`` with its text. A part
    that dies without a result raises :class:`PartError` naming its exit code. If the caller
    is interrupted (an exception, ``KeyboardInterrupt``, ``SystemExit``), the parts still
    running get ``SIGTERM`` (they leave through ``SystemExit``) and are waited for before it
    propagates; the parts' log records are handled by the caller's loggers as they come.
    """
    ctx = _context()
    level = logging.getLogger().getEffectiveLevel()
    procs, pipes, lifelines, queues, relays = [], [], [], [], []
    finished = False
    try:
        for args in args_per_part:
            receive, send = ctx.Pipe(duplex=False)
            watched, lifeline = ctx.Pipe(duplex=False)
            lifelines.append(lifeline)  # before the start: an interrupted start is covered
            log_queue = ctx.Queue()
            queues.append(log_queue)
            relays.append(_LogRelay(log_queue))
            proc = ctx.Process(
                target=_part_main,
                args=(function, tuple(args), send, watched, log_queue, level),
            )
            proc.start()
            send.close()  # the child's end: EOF here once the child has gone
            watched.close()  # the child's end: EOF there once this process has gone
            procs.append(proc)
            pipes.append(receive)
        outcomes = _gather(procs, pipes)
        finished = True
    except BaseException:
        for proc in procs:
            if proc.is_alive():
                proc.terminate()
        _join(procs, grace=15.0)  # SIGTERM'd: they finish a write and leave
        raise
    finally:
        for lifeline in lifelines:
            lifeline.close()
        # Every part has ended: the queues hold what they logged, drained here (a part
        # terminated mid-record may have torn its own: that relay is then left behind).
        for relay in relays:
            relay.stop(timeout=10.0 if finished else 2.0)
        for log_queue in queues:
            log_queue.close()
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
                outcomes[k] = pickle.loads(conn.recv_bytes())
            except EOFError:  # the process ended without sending
                pass
            except Exception as err:  # a torn or unreadable result: named, not raised here
                outcomes[k] = (
                    "error",
                    PartError(f"part {k}'s result could not be read: {err}"),
                    "",
                )
            conn.close()
            del open_pipes[k]
    _join(procs, grace=60.0)
    return outcomes


def _join(procs, grace: float) -> None:
    # Parts whose results arrived (or whose pipes closed) exit on their own; those that do
    # not within ``grace`` seconds, together (stuck flushing a log queue, say), are
    # terminated, and those still there 10 s later killed.
    for timeout, stop in ((grace, "terminate"), (10.0, "kill"), (None, None)):
        deadline = None if timeout is None else time.monotonic() + timeout
        for proc in procs:
            proc.join(None if deadline is None else max(0.0, deadline - time.monotonic()))
        left = [proc for proc in procs if proc.exitcode is None]
        if not left:
            return
        for proc in left:
            log.warning("part process %d did not exit: %s", proc.pid, stop)
            getattr(proc, stop)()


__all__ = ["PRELOAD", "PartError", "pack_parts", "run_parts"]
