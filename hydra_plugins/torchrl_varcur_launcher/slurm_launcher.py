"""``hydra/launcher=slurm``: Hydra's submitit Slurm launcher, whose jobs hold the scheduler's
warning and handle it at the trainer's safe points.

Unheld, Slurm's ``--signal`` warning could land inside OmegaConf (Hydra composing the job's
config, the trainer validating it or writing it into a checkpoint), which turned submitit's
requeue exit into an ``UnboundLocalError``: a failed job, not a requeued one, and the sweep
stopped. Held (:func:`torchrl_varcur.records.signals.held_job`), submitit's handler runs at
the start of the next training cycle, or at once in a split pack's parent while it waits on
its parts. A warning is held about half of ``signal_delay_s`` at most, then handled wherever
the job is: a warning handled late is a job killed at its time limit. Once the job has
returned the warning is ignored: the job is done.
"""

from __future__ import annotations

import signal
from typing import Any

from torchrl_varcur.records.signals import DEFERRED_SIGNALS, held_job

try:  # the sweep extra: pip install -e ".[sweep]"
    from hydra_plugins.hydra_submitit_launcher import submitit_launcher as _submitit
except ImportError:  # Hydra scans every plugin module; without submitit this one has none
    _submitit = None

if _submitit is not None:

    class SlurmLauncher(_submitit.SlurmLauncher):
        """submitit's Slurm launcher; each job runs inside :func:`held_job`, its warning
        (submitit's ``SUBMITIT_PREEMPT_SIGNAL``, ``USR2`` by default) held at most
        ``signal_delay_s / 2``."""

        def __call__(self, *args: Any, **kwargs: Any) -> Any:
            from submitit import JobEnvironment  # lazily, as the base class does

            warning = JobEnvironment._usr_sig()
            delay = float(self.params.get("signal_delay_s") or 120)
            held = tuple(dict.fromkeys((*DEFERRED_SIGNALS, warning)))
            # Once the job returns it is done: a warning while submitit writes its result
            # must not requeue it, so the warning is ignored from then on.
            with held_job(held, delay / 2, after={warning: signal.SIG_IGN}):
                return super().__call__(*args, **kwargs)
