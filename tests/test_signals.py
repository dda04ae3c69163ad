"""A scheduler's signals held through a Slurm job (``torchrl_varcur.records.signals`` and
``hydra/launcher=slurm``): Slurm's warning is handled at the trainer's safe points (each
cycle's start), never inside OmegaConf.

The failure it prevents: submitit's handler leaves through ``SystemExit``, and OmegaConf's
``try/finally`` blocks can turn that into another error (in CI an ``UnboundLocalError`` in
``_set_value``; in a probe here, a ``SystemExit`` timed at random through compose and the
trainer's build, an ``AttributeError`` in ``flag_override`` once in 150 tries): a failed
job. Too rare for a random test to catch, so the tests below send the signal at chosen
points, with a handler that records without exiting wherever a check must run after it.
"""

import os
import signal

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.plugins import Plugins
from hydra.plugins.launcher import Launcher
from hydra.utils import get_class
from omegaconf import OmegaConf

from torchrl_varcur.records import signals
from torchrl_varcur.records.signals import (
    DeferredSignals,
    held_job,
    honour_job_signals,
    job_signals_unheld,
)
from torchrl_varcur.trainers import VarianceTrainer

from .test_trainer import ROOT, make_cfg

USR2 = signal.SIGUSR2


def warn():
    os.kill(os.getpid(), USR2)


@pytest.fixture
def recorder():
    """A USR2 handler that records each call and returns: what a check after it can see."""
    seen = []

    def handler(signum, frame):
        seen.append(signum)

    previous = signal.signal(USR2, handler)
    yield handler, seen
    signal.signal(USR2, previous)


@pytest.fixture
def requeuer():
    """A stand-in for submitit's USR2 handler (checkpoint, requeue, ``sys.exit(-1)``)."""
    seen = []

    def handler(signum, frame):
        seen.append(signum)
        raise SystemExit(-1)

    previous = signal.signal(USR2, handler)
    yield handler, seen
    signal.signal(USR2, previous)


def test_a_held_job_handles_its_signals_once_at_each_safe_point(recorder):
    handler, seen = recorder
    steps = []
    with held_job():
        warn()
        warn()  # twice before the safe point: handled once
        cfg = OmegaConf.merge(OmegaConf.create({"variant": {"name": "tv"}}), {"seed": 1})
        steps.append((cfg.variant.name, list(seen)))
        honour_job_signals()
        steps.append(list(seen))
        warn()  # the hold goes on after a handler that returns
        steps.append(list(seen))
        honour_job_signals()
        steps.append(list(seen))
        honour_job_signals()  # nothing arrived since: nothing handled
        steps.append(list(seen))
        warn()  # after the last safe point: the job returns, so it is done
    assert steps == [("tv", []), [USR2], [USR2], [USR2, USR2], [USR2, USR2]]
    assert seen == [USR2, USR2] and signal.getsignal(USR2) is handler
    assert signals._job is None  # no hold is left for a later safe point to find


def test_a_held_warning_exits_at_the_safe_point_and_the_handler_is_back(requeuer):
    handler, seen = requeuer
    steps = []
    with pytest.raises(SystemExit), held_job():
        warn()
        steps.append(list(seen))
        honour_job_signals()
        steps.append("after the safe point")  # not reached: the handler exits there
    assert steps == [[]] and seen == [USR2]
    assert signal.getsignal(USR2) is handler


def test_a_job_that_raises_has_its_held_warning_handled(recorder):
    # (Hydra's task runner catches a task's exceptions: this is a failure of its set-up)
    handler, seen = recorder
    with pytest.raises(KeyError), held_job():
        warn()
        assert seen == []
        raise KeyError("the job failed")
    assert seen == [USR2]  # handled as the failure leaves: a warning then requeues it


def test_a_job_unheld_for_a_while_lets_signals_act_then_holds_again(recorder):
    handler, seen = recorder
    steps = []
    with held_job():
        warn()
        steps.append(list(seen))
        with job_signals_unheld():
            steps.append(list(seen))  # what was held is handled as the pause starts
            warn()  # unheld: at once
            steps.append(list(seen))
        warn()  # held again
        steps.append(list(seen))
    assert steps == [[], [USR2], [USR2, USR2], [USR2, USR2]]
    assert seen == [USR2, USR2] and signal.getsignal(USR2) is handler


def test_a_signal_held_past_max_hold_s_is_handled_where_the_code_is(recorder):
    import time

    handler, seen = recorder
    steps = []
    # 1 s windows: under two pytest workers on two cores a step may pause a few hundred ms.
    with held_job(max_hold_s=1.0):
        warn()
        steps.append(list(seen))
        for _ in range(300):  # busy, with no safe point: the timer's interrupt handles it
            time.sleep(0.01)
        steps.append(list(seen))
        warn()  # handled as at a safe point: the hold goes on
        steps.append(list(seen))
        honour_job_signals()  # before its own deadline: handled here, its timer cancelled
        steps.append(list(seen))
        time.sleep(1.5)  # past that deadline: nothing more
        steps.append(list(seen))
    assert steps == [[], [USR2], [USR2], [USR2, USR2], [USR2, USR2]]
    assert signal.getsignal(USR2) is handler
    with pytest.raises(ValueError, match="max_hold_s must be positive"):
        DeferredSignals(max_hold_s=0)


def test_a_deadline_honoured_inside_a_signals_record_leaves_no_timer(recorder):
    """The deadline's interrupt can run between a signal's record and its timer's arming:
    that signal is then handled by the interrupt, and no timer may be left to handle it a
    second time one ``max_hold_s`` later."""
    import time

    handler, seen = recorder

    class InterruptedOnce(list):  # the timer's interrupt, just after the record
        def append(self, signum):
            super().append(signum)
            if len(seen) == 0:
                held.honour()

    with held_job(max_hold_s=0.3) as held:
        held.arrived = InterruptedOnce()
        warn()
        assert seen == [USR2] and held._timer is None
        for _ in range(100):  # past the deadline a stray timer would have
            time.sleep(0.01)
    assert seen == [USR2]


def test_a_deadline_cleared_while_it_is_read_is_no_error(monkeypatch):
    """The deadline's interrupt can honour (and clear the deadline) while a later signal's
    record reads it: the check reads it once, instead of raising inside a handler."""
    import types

    held = DeferredSignals(max_hold_s=10.0)
    held._deadline = 5.0

    def clock():  # the interrupt, run as the clock returns
        held._deadline = None
        return 6.0

    monkeypatch.setattr(signals, "time", types.SimpleNamespace(monotonic=clock))
    assert held._expired()


def test_without_a_held_job_the_safe_points_do_nothing(recorder):
    handler, seen = recorder
    honour_job_signals()
    with job_signals_unheld():
        assert seen == []
    warn()
    assert seen == [USR2]


def test_a_write_held_inside_the_job_hands_its_signal_to_the_job(recorder):
    # an atomic checkpoint defers on its own; its end hands the signal to the job's hold,
    # which keeps it until the next safe point
    handler, seen = recorder
    with held_job() as job:
        with DeferredSignals():
            warn()
        steps = [list(seen), list(job.arrived)]
        honour_job_signals()
        steps.append(list(seen))
    assert steps == [[], [USR2], [USR2]]


def test_a_hold_released_before_an_inner_one_ends_leaves_no_stale_handler(recorder):
    handler, seen = recorder
    with held_job() as job:
        with DeferredSignals():  # its end puts back the job's recorder, released by then
            job.release()
        warn()  # reaches the handler at once, not a released hold's record
        steps = [list(seen)]
    warn()
    assert steps == [[USR2]] and seen == [USR2, USR2]
    assert signal.getsignal(USR2) is handler


def test_a_hold_cannot_be_entered_twice():
    held = DeferredSignals()
    with held, pytest.raises(RuntimeError, match="already holds"), held:
        pass


def test_the_trainer_handles_a_warning_at_the_start_of_the_next_cycle(
    recorder, tmp_path, monkeypatch
):
    # one warning while the trainer is built, one in the middle of cycle 0's update: each is
    # handled at the start of a cycle, with the cycles before it complete
    handler, seen = recorder
    when = []
    trainer = None

    def handled(signum, frame):
        when.append(("handled", trainer.cycle))

    signal.signal(USR2, handled)
    with held_job():
        trainer = VarianceTrainer(make_cfg("variant=tv", "cycles=3"), tmp_path / "run")
        warn()
        optimise = trainer.optimise

        def optimise_and_warn(rollout):
            if trainer.cycle == 0:
                warn()
                when.append(("warned in the update of cycle", trainer.cycle))
            return optimise(rollout)

        monkeypatch.setattr(trainer, "optimise", optimise_and_warn)
        trainer.fit()
    assert when == [("handled", 0), ("warned in the update of cycle", 0), ("handled", 1)]
    assert trainer.cycle == 3


def test_a_split_packs_parent_lets_signals_act_while_it_waits(recorder, tmp_path, monkeypatch):
    from torchrl_varcur.trainers import trainer as trainer_module

    handler, seen = recorder
    waiting = []

    def run_parts(function, args):  # the parent's wait, without starting the parts
        waiting.append(signal.getsignal(USR2) is handler)
        warn()
        waiting.append(list(seen))
        return [([], {}), ([{"seed": 2}], {})]

    monkeypatch.setattr(trainer_module, "run_parts", run_parts)
    cfg = make_cfg("variant=tv", "seeds=4", "processes=2")
    with held_job():
        trainer = VarianceTrainer(cfg, tmp_path / "pack")
        assert trainer.engine is None  # the parent builds nothing: its parts train
        warn()
        assert seen == []
        assert trainer.fit() == [{"seed": 2}]
        warn()  # after the wait: held again
        assert seen == [USR2, USR2]
    assert waiting == [True, [USR2, USR2]]


def test_the_slurm_launcher_holds_the_signals_through_each_job(recorder, monkeypatch):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    handler, seen = recorder
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
    target = cfg.hydra.launcher._target_
    Plugins.instance().discover(Launcher)
    assert target in Plugins.instance().class_name_to_class  # Hydra's own lookup finds it
    cls = get_class(target)
    # submitit's launcher by name: Hydra's plugin scan re-executes its module, so the class
    # our launcher subclassed need not be the module's attribute now
    (base,) = [
        c
        for c in cls.__mro__[1:]
        if f"{c.__module__}.{c.__qualname__}"
        == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    ]
    during = []

    def job(self, *args, **kwargs):  # the base launcher's job: compose, then run the task
        warn()
        during.append(list(seen))
        honour_job_signals()  # the trainer's safe point
        during.append(list(seen))
        return "job return"

    monkeypatch.setattr(base, "__call__", job)
    assert cls()(["seed=0"], "hydra.sweep.dir", 0, "job_id_for_0", {}) == "job return"
    assert during == [[], [USR2]]
    # returned: a warning while submitit writes the result is ignored (the job is done)
    assert signal.getsignal(USR2) is signal.SIG_IGN
