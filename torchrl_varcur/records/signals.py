"""A scheduler's signals, held where their handlers would break a file or a job's start.

Slurm warns a job that its time is up with ``--signal`` (submitit's ``USR2``, whose handler
requeues the job and leaves through ``SystemExit``), and preemption sends ``TERM``. Python
runs such a handler between any two bytecodes: inside ``torch.save`` it breaks the
checkpoint being written, and inside OmegaConf (while Hydra composes a job's config or the
trainer validates it) the library's ``try/finally`` blocks turn the exit into an
``UnboundLocalError`` or ``AttributeError``: Hydra then reports a failed job instead of a
requeued one. :class:`DeferredSignals` holds them over such a stretch;
:func:`held_job_start` and :func:`release_job_start` hold them from a Slurm job's start (our
Slurm launcher, ``hydra/launcher=slurm``) until its training begins.
"""

from __future__ import annotations

import contextlib
import signal
import threading

#: The signals a scheduler warns or stops a job with (Slurm's --signal, submitit's USR2,
#: preemption's TERM): their handlers wait until a file being written is complete, and
#: through a Slurm job's start.
DEFERRED_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGUSR1", "SIGUSR2", "SIGTERM") if hasattr(signal, name)
)


class DeferredSignals:
    """Hold the Python handlers of ``signals`` while the block runs (``with``): a signal that
    arrives is recorded and raised again, once, when the block ends or :meth:`release` is
    called, whichever comes first. A handler that checkpoints and requeues (submitit's) or
    exits would otherwise run inside ``torch.save``'s Python callbacks and break the file
    being written, or inside OmegaConf, whose ``try/finally`` blocks turn its ``SystemExit``
    into another error. Outside the main thread (where handlers cannot be replaced) the block
    runs as it is. Holds nest: an inner one's release reaches the outer one's record."""

    def __init__(self, signals=DEFERRED_SIGNALS):
        self.signals = tuple(signals)
        self.arrived: list[int] = []
        self._installed: dict = {}

    def _record(self, signum, frame) -> None:
        self.arrived.append(signum)

    def __enter__(self) -> DeferredSignals:
        if threading.current_thread() is not threading.main_thread():
            return self
        # A handler installed outside Python (getsignal: None) cannot be put back: left alone.
        previous = {s: signal.getsignal(s) for s in self.signals}
        try:
            for s, handler in previous.items():
                if handler is not None:
                    signal.signal(s, self._record)
                    self._installed[s] = handler
        except BaseException:
            self.release()
            raise
        return self

    def release(self) -> None:
        """The handlers back in place, then each signal that arrived raised once: its handler
        runs now (one that exits ends the others' turn too). Later calls do nothing."""
        installed, self._installed = self._installed, {}
        for s, handler in installed.items():
            signal.signal(s, handler)
        arrived, self.arrived = list(dict.fromkeys(self.arrived)), []
        for s in arrived:
            signal.raise_signal(s)

    def __exit__(self, *exc) -> None:
        self.release()


def deferred_signals(signals=DEFERRED_SIGNALS) -> DeferredSignals:
    """The scheduler's ``signals`` held while a ``with`` block runs: :class:`DeferredSignals`."""
    return DeferredSignals(signals)


_job_start: DeferredSignals | None = None


@contextlib.contextmanager
def held_job_start(signals=DEFERRED_SIGNALS):
    """The job's start, with ``signals`` held until :func:`release_job_start` (training
    begins) or the block's end, whichever comes first."""
    global _job_start
    with DeferredSignals(signals) as held:
        previous, _job_start = _job_start, held
        try:
            yield held
        finally:
            _job_start = previous


def release_job_start() -> None:
    """Training begins: a signal held since the job's start is handled now (its handler may
    exit from here). Nothing is held outside :func:`held_job_start`: then nothing happens."""
    if _job_start is not None:
        _job_start.release()
