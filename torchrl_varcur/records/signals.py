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
  ``hydra/launcher=slurm``); the trainer handles them at its safe points
  (:func:`honour_job_signals`, at each cycle's start) or ends the hold where it only waits
  (:func:`release_job_signals`, a split pack's parent waiting on its parts).
"""

from __future__ import annotations

import contextlib
import signal
import threading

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
    inner one releases on to the handler it held."""

    def __init__(self, signals=DEFERRED_SIGNALS):
        self.signals = tuple(signals)
        self.arrived: list[int] = []
        self._saved: dict = {}  # the handlers held, put back by release
        self._holding = False

    def _record(self, signum, frame) -> None:
        if self._holding:
            self.arrived.append(signum)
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

    def _restore(self) -> list[int]:
        self._holding = False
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

    def discard(self) -> None:
        """The handlers back in place; the signals that arrived are dropped."""
        if self._holding and _main_thread():
            self._restore()

    def __exit__(self, *exc) -> None:
        self.release()


def deferred_signals(signals=DEFERRED_SIGNALS) -> DeferredSignals:
    """The scheduler's ``signals`` held while a ``with`` block runs: :class:`DeferredSignals`."""
    return DeferredSignals(signals)


_job: DeferredSignals | None = None


@contextlib.contextmanager
def held_job(signals=DEFERRED_SIGNALS):
    """A job run with ``signals`` held: handled at :func:`honour_job_signals` (the trainer's
    safe points) or from :func:`release_job_signals` on. A job that returns is done: a
    signal still held is dropped. One that raises gets it handled (a warning then requeues
    it, as it would have unheld)."""
    global _job
    held = DeferredSignals(signals)
    previous, _job = _job, held
    try:
        with held:
            yield held
            held.discard()
    finally:
        _job = previous


def honour_job_signals() -> None:
    """A safe point of a held job (the start of a training cycle): a signal held since the
    last one is handled now, and its handler may exit from here. Outside :func:`held_job`
    nothing is held and nothing happens."""
    if _job is not None:
        _job.honour()


def release_job_signals() -> None:
    """The held job's signals handled now and no longer held (a split pack's parent, which
    only waits on its parts from here). Outside :func:`held_job` nothing happens."""
    if _job is not None:
        _job.release()
