"""``hydra/launcher=slurm``: Hydra's submitit Slurm launcher, whose jobs hold the scheduler's
signals and handle them at the trainer's safe points.

Unheld, Slurm's ``--signal`` warning could land inside OmegaConf (Hydra composing the job's
config, the trainer validating it or writing it into a checkpoint), which turned submitit's
requeue exit into an ``UnboundLocalError``: a failed job, not a requeued one, and the sweep
stopped. Held (:func:`torchrl_varcur.records.signals.held_job`), submitit's handler runs at
the start of the next training cycle, or at once in a split pack's parent, which only waits
on its parts. A warning that comes after the last cycle's start is dropped once the job
returns: it is done. Slurm's signal delay (``signal_delay_s``, 120 s by default) must
therefore exceed the start of a job plus one cycle and an evaluation.
"""

from __future__ import annotations

from typing import Any

from torchrl_varcur.records.signals import held_job

try:  # the sweep extra: pip install -e ".[sweep]"
    from hydra_plugins.hydra_submitit_launcher import submitit_launcher as _submitit
except ImportError:  # Hydra scans every plugin module; without submitit this one has none
    _submitit = None

if _submitit is not None:

    class SlurmLauncher(_submitit.SlurmLauncher):
        """submitit's Slurm launcher; each job runs inside :func:`held_job`."""

        def __call__(self, *args: Any, **kwargs: Any) -> Any:
            with held_job():
                return super().__call__(*args, **kwargs)
