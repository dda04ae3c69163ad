"""A scheduler's signals held over a Slurm job's start (``torchrl_varcur.records.signals``
and ``hydra/launcher=slurm``): Slurm's warning that lands while Hydra composes the job's
config or the trainer is built is handled as training begins, not inside OmegaConf.

The failure it prevents: submitit's handler leaves through ``SystemExit``, and OmegaConf's
``try/finally`` blocks can turn that into another error (in CI an ``UnboundLocalError`` in
``_set_value``; in a probe here an ``AttributeError`` in ``flag_override``): a failed job. It
is rare (1 of 450 warnings timed at random through a start, 2026-12-23), too rare for a
random test to catch: the tests below put the signal at a chosen point instead.
"""

import os
import signal

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import get_class
from omegaconf import OmegaConf

from torchrl_varcur.records.signals import DeferredSignals, held_job_start, release_job_start
from torchrl_varcur.trainers import VarianceTrainer

from .test_trainer import ROOT, make_cfg


@pytest.fixture
def requeue_handler():
    """A stand-in for submitit's USR2 handler (checkpoint, requeue, ``sys.exit(-1)``): it
    records what it saw and exits."""
    seen = []

    def handler(signum, frame):
        seen.append(signum)
        raise SystemExit(-1)

    previous = signal.signal(signal.SIGUSR2, handler)
    yield handler, seen
    signal.signal(signal.SIGUSR2, previous)


def test_a_signal_held_through_the_start_is_handled_once_at_release(requeue_handler):
    handler, seen = requeue_handler
    done = []
    with pytest.raises(SystemExit), held_job_start():
        os.kill(os.getpid(), signal.SIGUSR2)
        os.kill(os.getpid(), signal.SIGUSR2)  # twice: handled once
        # OmegaConf work after the signal: it runs whole, as the job's composition would
        cfg = OmegaConf.merge(OmegaConf.create({"variant": {"name": "tv"}}), {"seed": 1})
        done.append(cfg.variant.name)
        assert seen == []
        release_job_start()
        done.append("after release")  # not reached: the handler exits from release
    assert done == ["tv"] and seen == [signal.SIGUSR2]
    assert signal.getsignal(signal.SIGUSR2) is handler


def test_a_signal_held_through_a_start_that_never_trains_is_handled_at_its_end(
    requeue_handler,
):
    handler, seen = requeue_handler
    with pytest.raises(SystemExit), held_job_start():  # e.g. a complete run, skipped
        os.kill(os.getpid(), signal.SIGUSR2)
        assert seen == []
    assert seen == [signal.SIGUSR2] and signal.getsignal(signal.SIGUSR2) is handler


def test_without_a_held_start_release_does_nothing_and_signals_act_at_once(requeue_handler):
    handler, seen = requeue_handler
    release_job_start()  # outside held_job_start: nothing held, nothing raised
    assert seen == []
    with pytest.raises(SystemExit):
        os.kill(os.getpid(), signal.SIGUSR2)
    assert seen == [signal.SIGUSR2]


def test_a_write_held_inside_the_start_hands_its_signal_to_the_start(requeue_handler):
    # an atomic checkpoint written during the start defers on its own; its release hands the
    # signal to the start's hold, which keeps it until training begins
    handler, seen = requeue_handler
    with pytest.raises(SystemExit), held_job_start() as start:
        with DeferredSignals():
            os.kill(os.getpid(), signal.SIGUSR2)
        assert seen == [] and start.arrived == [signal.SIGUSR2]
        release_job_start()
    assert seen == [signal.SIGUSR2]


def test_training_begins_by_handling_the_held_signal(requeue_handler, tmp_path):
    handler, seen = requeue_handler
    cfg = make_cfg("variant=tv")
    with pytest.raises(SystemExit), held_job_start():
        trainer = VarianceTrainer(cfg, tmp_path / "run")
        os.kill(os.getpid(), signal.SIGUSR2)  # the warning lands while the trainer is built
        assert seen == []
        trainer.fit()
    assert seen == [signal.SIGUSR2]
    assert trainer.cycle == 0  # handled before the first cycle: nothing half-done


def test_the_slurm_launcher_holds_the_scheduler_signals_through_each_job(
    requeue_handler, monkeypatch
):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    handler, seen = requeue_handler
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
    cls = get_class(cfg.hydra.launcher._target_)
    # submitit's launcher by name: Hydra's plugin scan re-executes its module, so the class
    # object our launcher subclassed need not be the module's attribute now
    (base,) = [
        c
        for c in cls.__mro__[1:]
        if f"{c.__module__}.{c.__qualname__}"
        == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    ]
    during = []

    def job(self, *args, **kwargs):  # the base launcher's job: compose, then run the task
        during.append(signal.getsignal(signal.SIGUSR2) is handler)
        os.kill(os.getpid(), signal.SIGUSR2)
        during.append(list(seen))
        return "job return"

    monkeypatch.setattr(base, "__call__", job)
    with pytest.raises(SystemExit):
        cls()(["seed=0"], "hydra.sweep.dir", 0, "job_id_for_0", {})
    assert during == [False, []]  # held while the job ran, handled as it returned
    assert seen == [signal.SIGUSR2] and signal.getsignal(signal.SIGUSR2) is handler
