"""A scheduler's signals, held where their handlers would break a file or a job.

Slurm warns a job that its time is up with ``--signal`` (submitit's ``USR2``, whose handler
requeues the job and leaves through ``SystemExit``), and preemption sends ``TERM``. Python
runs such a handler between any two bytecodes: inside ``torch.save`` it breaks the
checkpoint being written, and inside OmegaConf (Hydra composing a job's config, the trainer
validating it or writing it into a checkpoint) the library's ``try/finally`` blocks can turn
the exit into an ``UnboundLocalError`` or ``AttributeError``: Hydra then reports a failed
job instead of a requeued one.

* :class:`DeferredSignals` holds them over a stretch of code (an atomic write);
* :func:`held_job` holds them through a whole Slurm job (our launcher,
  ``hydra/launcher=slurm``), for at most ``max_hold_s`` after one arrives; the trainer
  handles them at its safe points (:func:`honour_job_signals`, at each cycle's start) and
  lets them act at once where it only waits (:func:`job_signals_unheld`, a split pack's
  parent waiting on its parts).
"""

from __future__ import annotations

import _thread
import contextlib
import signal
import threading
import time

#: The signals a scheduler warns or stops a job with (Slurm's --signal, submitit's USR2,
#: preemption's TERM): their handlers wait until a file being written is complete, and in
#: a Slurm job until the trainer's next safe point.
DEFERRED_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGUSR1", "SIGUSR2", "SIGTERM") if hasattr(signal, name)
)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class DeferredSignals:
    """Hold the Python handlers of ``signals`` while the block runs (``with``): a signal that
    arrives is recorded and raised again, once, when the block ends or :meth:`release` is
    called, whichever comes first; :meth:`honour` handles what arrived and goes on holding.
    A handler that checkpoints and requeues (submitit's) or exits would otherwise run inside
    ``torch.save``'s Python callbacks or OmegaConf's ``try/finally`` blocks. Outside the main
    thread (where handlers cannot be replaced) nothing is held. Holds nest: an inner one's
    release reaches the outer one's record, and an outer one released first hands what the
    inner one releases on to the handler it held.

    ``max_hold_s``: a signal is held about that long at most, counted from the first one
    held. Then it is handled wherever the code is, as at a safe point (a timer thread
    interrupts the main thread): a scheduler's warning acted on late is a job killed at its
    time limit, not requeued."""

    def __init__(self, signals=DEFERRED_SIGNALS, max_hold_s: float | None = None):
        if max_hold_s is not None and not max_hold_s > 0:
            raise ValueError(f"max_hold_s must be positive, got {max_hold_s}")
        self.signals = tuple(signals)
        self.max_hold_s = max_hold_s
        self.arrived: list[int] = []
        self._saved: dict = {}  # the handlers held, put back by release
        self._holding = False
        self._deadline: float | None = None
        self._timer: threading.Timer | None = None

    def _record(self, signum, frame) -> None:
        if self._holding:
            self.arrived.append(signum)
            if self._expired():  # held too long: handled here and now, as at a safe point
                self.honour()
            else:
                self._arm(signum)
            return
        # Released, yet still installed (an inner hold that ended later put it back): the
        # signal goes to the handler this hold had saved, now and from now on.
        signal.signal(signum, self._saved[signum])
        signal.raise_signal(signum)

    def __enter__(self) -> DeferredSignals:
        if self._holding:
            raise RuntimeError("this DeferredSignals already holds its signals")
        if not _main_thread():
            return self
        # A handler installed outside Python (getsignal: None) cannot be put back: left alone.
        self._saved = {s: h for s in self.signals if (h := signal.getsignal(s)) is not None}
        self._holding = True
        try:
            self._install()
        except BaseException:
            self.release()
            raise
        return self

    def _install(self) -> None:
        for s in self._saved:
            signal.signal(s, self._record)

    def _expired(self) -> bool:
        # Read once: the deadline's interrupt can honour (and clear it) between two reads.
        deadline = self._deadline
        return deadline is not None and time.monotonic() >= deadline

    def _arm(self, signum: int) -> None:
        # The first signal held starts the clock; at the deadline a timer thread simulates
        # it in the main thread (interrupt_main: no signal reaches the process, and none at
        # all once Python's handler is SIG_DFL or SIG_IGN), so that it is handled even if no
        # safe point comes. A timer that fires after the hold has ended finds it gone. With
        # nothing held (the deadline's interrupt honoured it between its record and here)
        # there is nothing to time.
        if self.max_hold_s is None or self._deadline is not None or not self.arrived:
            return
        self._deadline = time.monotonic() + self.max_hold_s
        if self._timer is not None:  # a signal nested in this call armed one already
            self._timer.cancel()
        self._timer = timer = threading.Timer(self.max_hold_s, self._interrupt, (signum,))
        timer.daemon = True
        timer.start()

    def _interrupt(self, signum: int) -> None:
        # Known window: a release in the main thread between this check and the interrupt
        # leaves the interrupt to the handler put back, which then runs a second time. It
        # needs a thread switch at that instruction; nothing here can close it, as the
        # interrupt is handled at whichever instruction the main thread reaches next.
        if self._holding and self._timer is threading.current_thread():
            _thread.interrupt_main(signum)

    def _restore(self) -> list[int]:
        self._holding = False
        self._deadline = None
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        for s, handler in self._saved.items():
            signal.signal(s, handler)
        arrived, self.arrived = list(dict.fromkeys(self.arrived)), []
        return arrived

    def release(self) -> None:
        """The handlers back in place, then each signal that arrived raised once: its handler
        runs now (one that exits ends the others' turn too). Later calls do nothing."""
        if not (self._holding and _main_thread()):
            return
        for s in self._restore():
            signal.raise_signal(s)

    def honour(self) -> None:
        """A safe point: the signals that arrived so far are handled now, as by
        :meth:`release` (a handler may exit from here); if their handlers return, the hold
        goes on."""
        if not (self._holding and self.arrived and _main_thread()):
            return
        self.release()
        self._holding = True
        self._install()

    @contextlib.contextmanager
    def paused(self):
        """The block runs unheld: the signals that arrived are handled as it starts, and
        those that arrive during it act at once; after it the hold goes on."""
        if not (self._holding and _main_thread()):
            yield
            return
        self.release()
        try:
            yield
        finally:
            self._holding = True
            self._install()

    def discard(self, replace: dict | None = None) -> None:
        """The handlers back in place (for the signals in ``replace``, its handlers instead,
        with no moment between); the signals that arrived are dropped."""
        if self._holding and _main_thread():
            self._saved.update(replace or {})
            self._restore()

    def __exit__(self, *exc) -> None:
        self.release()


def deferred_signals(signals=DEFERRED_SIGNALS) -> DeferredSignals:
    """The scheduler's ``signals`` held while a ``with`` block runs: :class:`DeferredSignals`."""
    return DeferredSignals(signals)


_job: DeferredSignals | None = None


@contextlib.contextmanager
def held_job(signals=DEFERRED_SIGNALS, max_hold_s: float | None = None, after: dict | None = None):
    """A job run with ``signals`` held (each about ``max_hold_s`` at most): handled at
    :func:`honour_job_signals` (the trainer's safe points), at once inside
    :func:`job_signals_unheld`. A job that returns is done: a signal still held is dropped,
    and ``after`` names handlers to install then instead of the held ones (a finished job's
    warning ignored). An exception that leaves the block gets a held signal handled (a
    warning then requeues the job); Hydra's task runner catches a task's own exceptions, so
    that is an error of Hydra's or submitit's set-up, or a ``BaseException``."""
    global _job
    held = DeferredSignals(signals, max_hold_s)
    previous, _job = _job, held
    try:
        with held:
            yield held
            held.discard(after)
    finally:
        _job = previous


def honour_job_signals() -> None:
    """A safe point of a held job (the start of a training cycle): a signal held since the
    last one is handled now, and its handler may exit from here. Outside :func:`held_job`
    nothing is held and nothing happens."""
    if _job is not None:
        _job.honour()


@contextlib.contextmanager
def job_signals_unheld():
    """The block runs with the held job's signals acting at once (a split pack's parent,
    which only waits on its parts); the hold goes on after it. Outside :func:`held_job` the
    block runs as it is."""
    if _job is None:
        yield
        return
    with _job.paused():
        yield
