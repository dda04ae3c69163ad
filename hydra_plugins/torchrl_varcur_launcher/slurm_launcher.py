"""``hydra/launcher=slurm``: Hydra's submitit Slurm launcher, whose jobs hold the scheduler's
signals from their start until training begins.

Without the hold, Slurm's ``--signal`` warning could land while Hydra composed the job's
config or the trainer validated it, inside OmegaConf, which turned submitit's requeue exit
into an ``UnboundLocalError``: a failed job, not a requeued one, and the sweep stopped. Held,
it is handled by submitit as training begins
(:func:`torchrl_varcur.records.signals.release_job_start`, called by ``VarianceTrainer.fit``),
or when a job that does not train (a complete run, skipped) returns. Slurm's signal delay
must cover the start (``signal_delay_s``, 120 s by default; the start takes seconds).
"""

from __future__ import annotations

from typing import Any

from torchrl_varcur.records.signals import held_job_start

try:  # the sweep extra: pip install -e ".[sweep]"
    from hydra_plugins.hydra_submitit_launcher import submitit_launcher as _submitit
except ImportError:  # Hydra scans every plugin module; without submitit this one has none
    _submitit = None

if _submitit is not None:

    class SlurmLauncher(_submitit.SlurmLauncher):
        """submitit's Slurm launcher; each job runs inside :func:`held_job_start`."""

        def __call__(self, *args: Any, **kwargs: Any) -> Any:
            with held_job_start():
                return super().__call__(*args, **kwargs)
