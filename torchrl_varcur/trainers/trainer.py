"""The trainer: one loop for one seed or many (spec section 12).

:meth:`VarianceTrainer.fit` reads top to bottom like a single-file PPO: collect, estimate
(GAE and the variance signal), optimise, evaluate on schedule, record each seed's row,
checkpoint on schedule, finish. What differs between one seed and a pack is an engine the
trainer holds (:mod:`~torchrl_varcur.trainers.engines`: :class:`SingleSeed` or
:class:`SeedPack`), not a second loop; what each seed writes is its
:class:`~torchrl_varcur.trainers.run.SeedRun`'s. The pieces are TorchRL's (collector, GAE,
``ClipPPOLoss`` through ``ClipPPOVarianceLoss``, transforms, loggers). The variance term
enters in the engine's ``estimate`` (``loss.value_estimator``: GAE and the signal, once per
rollout) and inside ``ClipPPOVarianceLoss`` (where it meets the advantage).

Before any env is built the config is validated and each seed's directory checked against
its record (:func:`~torchrl_varcur.records.run_dir.check_run_dir`): a fresh run needs an
empty directory, a resume the checkpoint of the same number-changing config; a pack resumes
from its own ``checkpoints/pack.pt``.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time
import warnings

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from torchrl_varcur.errors import CheckpointError, ConfigError, NonFiniteError
from torchrl_varcur.objectives import realise
from torchrl_varcur.records.files import load_checkpoint
from torchrl_varcur.records.run_dir import (
    CHECKPOINT,
    CONFIG,
    SUMMARY,
    RunDirState,
    check_run_dir,
    config_differences,
    has_record,
    is_complete,
    pack_checkpoint,
    pack_checkpoints,
    read_summary,
    write_error,
)
from torchrl_varcur.records.signals import honour_job_signals, job_signals_unheld
from torchrl_varcur.trainers.components import (
    deterministic_rollout,
    fmt_rate,
    make_collector,
    make_eval_env,
    progress_bar,
    train_cycle,
)
from torchrl_varcur.trainers.config import validate_config
from torchrl_varcur.trainers.engines import SeedPack, SingleSeed, seed_run_dir
from torchrl_varcur.trainers.processes import pack_parts, run_parts
from torchrl_varcur.trainers.schema import TrainConfig

log = logging.getLogger(__name__)


class VarianceTrainer:
    """PPO with a reward-variance variant on a Panda task, for ``cfg.seeds`` seeds.

    Args:
        cfg: the composed Hydra config (``conf/config.yaml``), a plain mapping of the same
            keys, or a :class:`~torchrl_varcur.trainers.schema.TrainConfig`; validated first.
        run_dir: the run directory (one seed), or the job directory whose ``seed=<s>/``
            subdirectories are the seeds' run directories (a pack, ``seeds >= 2``).
        overrides: the job's command-line overrides, kept in each run's ``config.yaml``.
        run_state: what the directory holds, when the caller checked it already.
        part: the seeds this trainer trains, when it is one part of a pack split over
            processes (``processes=P``; :mod:`~torchrl_varcur.trainers.processes`). Without
            it, a trainer with ``processes > 1`` holds no engine: :meth:`fit` trains each
            part in its own process.

    With one seed, its run's attributes read through the trainer (``trainer.loss``,
    ``trainer.actor``, ``trainer.metrics``, ...); a pack's seeds are :attr:`runs`.
    """

    def __init__(
        self,
        cfg: DictConfig | TrainConfig,
        run_dir,
        overrides=None,
        run_state: RunDirState | None = None,
        part=None,
    ):
        self.cfg = cfg = validate_config(cfg)
        self.spec = realise(cfg.variant, cfg.form)
        self.job_dir = pathlib.Path(run_dir)
        overrides = list(overrides) if overrides is not None else None
        self.job_seeds = [cfg.seed + k for k in range(cfg.seeds)]
        self.parts = pack_parts(self.job_seeds, cfg.processes)
        if part is not None and list(part) not in self.parts:
            raise ConfigError(
                f"part {list(part)} is not one of the parts of seeds={cfg.seeds} "
                f"processes={cfg.processes}: {self.parts}"
            )
        self.seeds = list(part) if part is not None else self.job_seeds
        self.overrides_given = overrides
        self.engine = None
        if cfg.processes > 1 and part is None:  # the parts train in their own processes
            self._check_parts()
            # A part that holds nothing yet (killed, or failed while building, before its
            # first record) starts afresh when another part of the job holds something.
            holds = [self._part_holds(seeds) for seeds in self.parts]
            self.part_resume = [bool(cfg.resume) and (h or not any(holds)) for h in holds]
            found = [
                self._check_pack_dirs(seeds, resume)
                for seeds, resume in zip(self.parts, self.part_resume, strict=True)
            ]
            statuses = [status for status, _, _ in found]
            self.status, self.state = "resume", None
            if all(status == "complete" for status in statuses):
                self.status = "complete"
            elif all(status == "fresh" for status in statuses):
                self.status = "fresh"
            self._part_stopped = {}
            for seeds, (status, state, _) in zip(self.parts, found, strict=True):
                if status == "complete":
                    self._part_stopped.update(self._saved_stops(seeds, state))
        elif cfg.seeds == 1:
            found = run_state or check_run_dir(self.job_dir, self.config_dict(), bool(cfg.resume))
            self.status, self.state = found.status, found.checkpoint
            torch.set_num_threads(cfg.torch_threads)
            self.engine = SingleSeed(cfg, self.spec, self.job_dir, found, overrides)
        else:
            self._check_parts()
            self.status, self.state, states = self._check_pack_dirs(self.seeds)
            torch.set_num_threads(cfg.torch_threads)
            self.engine = SeedPack(
                cfg, self.spec, self.job_dir, self.seeds, states, overrides, self.job_seeds
            )
        self.cycle, self.wall_time = 0, 0.0

    # ---- what it holds ------------------------------------------------------------------
    @property
    def runs(self):
        """Each seed's :class:`~torchrl_varcur.trainers.run.SeedRun`, in seed order (none in
        a trainer whose pack is split over processes: its parts hold them)."""
        if self.engine is None:
            return self.__getattr__("runs")  # the split pack's error
        return self.engine.runs

    @property
    def run_dirs(self) -> dict[int, pathlib.Path]:
        """Each seed's run directory (seed -> path): the run's own, or ``seed=<s>/`` in a pack."""
        if self.cfg.seeds == 1:
            return {self.seeds[0]: self.job_dir}
        return {seed: seed_run_dir(self.job_dir, seed) for seed in self.seeds}

    @property
    def members(self):
        """A pack's seeds (:attr:`runs`)."""
        return self.engine.runs

    @property
    def live(self):
        """The seeds still training."""
        return [r for r in self.runs if r.stopped is None]

    @property
    def packed(self) -> bool:
        return self.cfg.seeds > 1

    @property
    def run_state(self) -> RunDirState:
        """What this attempt found: ``fresh``, ``resume`` or ``complete`` (with its checkpoint)."""
        return RunDirState(self.status, self.state)

    @property
    def stopped_seeds(self) -> dict[int, str]:
        """The seeds that stopped (seed -> why), in this attempt or one before it."""
        if self.engine is None:  # a pack split over processes: its parts said
            return dict(sorted(self._part_stopped.items()))
        state = self.state if self.status == "complete" else None
        return _stops(self.seeds, state, lambda: [r.stopped for r in self.runs])

    @property
    def overrides(self) -> list[str] | None:
        """The job's overrides as its record keeps them (a resumed run keeps its own)."""
        return self.runs[0].overrides

    @overrides.setter
    def overrides(self, value) -> None:
        for run in self.runs:
            run.overrides = list(value) if value is not None else None

    #: The trainer's own attributes; any other is its one seed's run's, then its engine's.
    _OWN = frozenset({"cfg", "spec", "job_dir", "seeds", "status", "state", "engine"})
    _OWN |= {"cycle", "wall_time", "job_seeds", "parts", "overrides_given", "_part_stopped"}
    _OWN |= {"part_resume"}

    def _owner(self, name: str):
        # Where an attribute the trainer does not hold itself lives: one seed's run, then the
        # engine (which holds the env, the optimizer, the policy; a pack's update).
        engine = self.__dict__.get("engine")
        if engine is None:
            return None
        if not engine.packed and hasattr(engine.run, name):
            return engine.run
        return engine if hasattr(engine, name) else None

    def __setattr__(self, name: str, value) -> None:
        # A name the class defines (a method, a property) or the trainer's own is set here;
        # any other goes where it is read from (trainer.optim = ... is the engine's optimizer,
        # trainer.logger = ... the run's logger), so that the loop uses what was set.
        owner = None if name in self._OWN or hasattr(type(self), name) else self._owner(name)
        if owner is None:
            object.__setattr__(self, name, value)
        else:
            setattr(owner, name, value)

    def __getattr__(self, name: str):
        owner = self._owner(name)
        if owner is None and self.__dict__.get("engine") is None and "parts" in self.__dict__:
            raise AttributeError(
                f"{name!r}: a pack split over processes (processes={self.cfg.processes}) "
                "trains its seeds in them, and this trainer holds none: read their records "
                "(run_dirs), or build the trainer of one part (part=...)"
            )
        if owner is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return getattr(owner, name)

    def config_dict(self) -> dict:
        """The config as plain values (choices as strings; a pack's ``seed`` is its first)."""
        return OmegaConf.to_container(OmegaConf.structured(self.cfg), enum_to_str=True)

    def make_eval_env(self, num_episodes: int, seed: int | None, pack=None):
        """An evaluation env of this config (:func:`~torchrl_varcur.trainers.components.make_eval_env`)."""
        return make_eval_env(self.cfg, num_episodes, seed, pack=pack)

    def evaluation_rollout(self, env, callback=None) -> TensorDictBase:
        """One episode per copy of ``env`` with the deterministic policy and training's frozen
        normaliser; ``callback(env, td)`` runs after every step (``EnvBase.rollout``'s)."""
        return deterministic_rollout(
            env, self.engine.env, self.engine.policy, self.cfg.ppo.eval_action, callback=callback
        )

    @classmethod
    def from_checkpoint(cls, path) -> VarianceTrainer:
        """A one-seed trainer restored from a run's ``checkpoints/last.pt`` (a single run's,
        or a packed seed's: the same format); its run directory is the parent's parent."""
        path = pathlib.Path(path)
        state = load_checkpoint(path)  # a clear error for a missing or corrupt file
        if "members" in state:
            raise CheckpointError(
                f"{path} is a pack's checkpoint (seeds={len(state['members'])}): load one "
                "seed's own, <job dir>/seed=<s>/checkpoints/last.pt, or resume the pack with "
                "resume=true on its job directory"
            )
        # A packed seed's record has the pack's seeds; alone, it is one seed's run.
        cfg = dict(state["config"], resume=True, seeds=1)
        trainer = cls(cfg, path.parent.parent, run_state=RunDirState("resume", state))
        trainer._restore(state)
        return trainer

    # ---- the loop -----------------------------------------------------------------------
    def fit(self):
        """Train every seed ``cfg.cycles`` cycles (from the checkpoint when resuming); returns
        the summary (one seed) or the finished seeds' summaries (a pack).

        In a Slurm job (``hydra/launcher=slurm``) the scheduler's signals are held and handled
        at the start of each cycle (:func:`~torchrl_varcur.records.signals.honour_job_signals`);
        a split pack's parent lets them act at once while it waits on its parts."""
        if self.engine is None:
            return self._fit_parts()
        if self.status == "complete":
            log.info("%s is complete: nothing to train", self.job_dir)
            summaries = [read_summary(r.run_dir) for r in self.runs]
            summaries = [s for s in summaries if s is not None and s.get("complete")]
            return summaries if self.packed else summaries[0]
        try:
            summaries = self._fit()
        except BaseException as err:
            if self.packed:  # the pack failed: every training seed records why
                for run in self.live:
                    write_error(run.run_dir, err)
            raise
        return summaries if self.packed else summaries[0]

    def _fit(self) -> list[dict]:
        cfg, state, engine = self.cfg, self.state, self.engine
        engine.begin(fresh=state is None)
        collector = make_collector(cfg, engine.env, engine.policy, engine.frames_per_cycle)
        # Restore after the collector's own first reset, so the next cycle starts exactly
        # where the checkpointed run would have.
        if state is not None:
            self._restore(state)
            log.info("resumed %s at cycle %d", self.job_dir, self.cycle)
        for run in self.live:
            own = None if state is None else state["members"][run.index] if self.packed else state
            run.begin_attempt(own)
        progress = progress_bar(cfg, self.cycle)
        started = time.perf_counter() - self.wall_time
        batches = iter(collector)
        try:
            while self.cycle < cfg.cycles:
                honour_job_signals()  # a Slurm job's warning, handled between cycles
                try:
                    rollout, losses, timings = train_cycle(self, batches)
                except NonFiniteError as err:  # a seed alone stops by failing the run
                    self.engine.fail(err)
                    raise
                if isinstance(losses, dict):  # the one-seed alias returns its seed's means
                    losses = [losses]
                self.wall_time = time.perf_counter() - started
                self.cycle += 1
                final = self.cycle == cfg.cycles
                evaluation = None
                if final or self.cycle % cfg.eval_every == 0:
                    evaluation = self.evaluate()
                    if isinstance(evaluation, dict):
                        evaluation = [evaluation]
                for k, run in enumerate(self.runs):
                    if run.stopped is not None:
                        continue
                    part = engine.part(rollout, k)
                    run.frames += part.numel()
                    run.wall_time = self.wall_time
                    row = run.cycle_row(part, losses[k], timings)
                    run.cycle = self.cycle
                    if evaluation is not None:
                        row.update(evaluation[k])
                    run.record_row(row)
                if not self.live:
                    break
                if final or self.cycle % cfg.checkpoint_every == 0:
                    self.save_checkpoint()
                progress.update(1)
                if not self.packed:
                    progress.set_postfix(
                        fps=f"{row['fps']:.0f}",
                        reward=f"{row['cycle_reward']:.2f}",
                        success=fmt_rate(row["eval_success"]),
                    )
        finally:
            progress.close()
            collector.shutdown()
        if not self.live:
            raise NonFiniteError(f"every seed of the pack in {self.job_dir} stopped")
        if state is not None and state["cycle"] >= cfg.cycles:
            self.save_checkpoint()  # resumed at the end: the seeds' files may predate it
        return [run.finish() for run in self.live]

    def _fit_parts(self) -> list[dict]:
        """Each part of the pack trained in its own process; the finished seeds' summaries."""
        if self.status == "complete":
            log.info("%s is complete: nothing to train", self.job_dir)
            summaries = [read_summary(d) for d in self.run_dirs.values()]
            return [s for s in summaries if s is not None and s.get("complete")]
        # One progress bar (the first part's): the parts share the terminal.
        args = [
            (
                dataclasses.replace(self.cfg, resume=resume, progress=self.cfg.progress and k == 0),
                str(self.job_dir),
                self.overrides_given,
                seeds,
            )
            for k, (seeds, resume) in enumerate(zip(self.parts, self.part_resume, strict=True))
        ]
        log.info(
            "training %d seeds in %d processes: %s",
            len(self.job_seeds),
            len(self.parts),
            ", ".join(f"{p[0]}-{p[-1]}" if len(p) > 1 else str(p[0]) for p in self.parts),
        )
        with job_signals_unheld():  # this process only waits here: a warning acts at once
            outcomes = run_parts(_fit_part, args)
        summaries = []
        for part_summaries, stopped in outcomes:
            summaries.extend(part_summaries)
            self._part_stopped.update(stopped)
        if not summaries:
            raise NonFiniteError(f"every seed of the pack in {self.job_dir} stopped")
        return summaries

    # A cycle's steps are the engine's, called through the trainer (a hook point, as TorchRL's
    # trainers offer: wrap or replace one here and the loop uses it).
    def _check_finite_rollout(self, rollout: TensorDictBase) -> None:
        self.engine._check_finite_rollout(rollout)

    def update_normaliser(self, rollout: TensorDictBase) -> None:
        """Merge the rollout's raw policy inputs into the running normaliser(s)."""
        self.engine.update_normaliser(rollout)

    def estimate(self, rollout: TensorDictBase) -> TensorDictBase:
        """Once per rollout: each seed's advantage (GAE) and variance signal, written into
        the rollout, which is returned."""
        return self.engine.estimate(rollout)

    def optimise(self, rollout: TensorDictBase) -> list[dict[str, float]]:
        """``epochs`` passes of shuffled minibatches; per seed, the mean of each loss term."""
        return self.engine.optimise(rollout)

    def evaluate(self) -> list[dict[str, float]]:
        """Each seed's deterministic policy on ``eval_episodes`` fresh episodes."""
        return self.engine.evaluate()

    def save_checkpoint(self) -> None:
        """The checkpoint, atomically: a run's ``last.pt``; a pack's ``pack.pt`` first, then
        each training seed's ``last.pt`` (so a kill between them cannot leave two cycles)."""
        self.engine.save_checkpoint(self.cycle, self.wall_time, self.config_dict())

    def _restore(self, state: dict) -> None:
        self.cycle, self.wall_time = self.engine.restore(state)
        for run in self.runs:
            run.cycle, run.wall_time = self.cycle, self.wall_time

    # ---- a pack's directory ---------------------------------------------------------------
    def _part_holds(self, seeds) -> bool:
        """Whether the job directory holds anything of the part of ``seeds``: its checkpoint
        or a seed's record."""
        if (self.job_dir / pack_checkpoint(seeds, self.job_seeds)).is_file():
            return True
        return any(has_record(seed_run_dir(self.job_dir, s)) for s in seeds)

    def _saved_stops(self, seeds, state) -> dict[int, str]:
        """The stopped seeds of a complete part (seed -> why): from its checkpoint, else from
        the seeds' summaries (records kept without checkpoints)."""
        return _stops(
            seeds,
            state,
            lambda: [
                (read_summary(seed_run_dir(self.job_dir, s)) or {}).get("stopped") for s in seeds
            ],
        )

    def _check_parts(self) -> None:
        """A pack resumes in the parts it was checkpointed in (each part's checkpoint holds
        its own seeds): another ``processes`` is refused, naming the one it had; a pack whose
        every seed is complete is complete in any split (a sweep re-run with another
        ``processes`` skips it)."""
        if all(_finished(seed_run_dir(self.job_dir, s)) for s in self.job_seeds):
            return
        expected = {pack_checkpoint(seeds, self.job_seeds) for seeds in self.parts}
        found = pack_checkpoints(self.job_dir)
        foreign = [path for path in found if path not in expected]
        if foreign:
            fits = [
                n
                for n in range(1, len(self.job_seeds) + 1)
                if set(found)
                <= {
                    pack_checkpoint(seeds, self.job_seeds)
                    for seeds in pack_parts(self.job_seeds, n)
                }
            ]
            hint = f"processes={' or '.join(map(str, fits))}" if fits else "the processes it had"
            raise ConfigError(
                f"the pack in {self.job_dir} was checkpointed in other parts than "
                f"processes={self.cfg.processes} makes ({', '.join(found)}): resume it with "
                f"{hint}, as it was trained"
            )

    def _check_pack_dirs(self, seeds, resume=None):
        """Each seed's directory as a single run's, then the pack's checkpoint (the resume
        state) of ``seeds`` (the job's, or one part's); ``resume`` defaults to the config's."""
        cfg = self.cfg
        resume = bool(cfg.resume) if resume is None else resume
        pack_file = pack_checkpoint(seeds, self.job_seeds)
        pack_path = self.job_dir / pack_file
        if has_record(self.job_dir):
            raise ConfigError(
                f"{self.job_dir} holds a single run ({CONFIG}, {SUMMARY} or {CHECKPOINT}), "
                "not a pack: a pack cannot use it; resume it with seeds=1, or choose another "
                "directory"
            )
        states = []
        for seed in seeds:
            seed_cfg = dataclasses.replace(cfg, seed=seed)
            config = OmegaConf.to_container(OmegaConf.structured(seed_cfg), enum_to_str=True)
            run_dir = seed_run_dir(self.job_dir, seed)
            # A seed with no record yet (a pack killed while writing its seeds' configs) is
            # fresh, whatever the attempt's resume.
            found = check_run_dir(run_dir, config, resume and has_record(run_dir))
            states.append(RunDirState(found.status))  # the pack's checkpoint is the state
        if not pack_path.is_file():
            if resume and all(_finished(seed_run_dir(self.job_dir, s)) for s in seeds):
                # Every seed's record is complete or says it stopped (committed records, or
                # another split's, keep no checkpoint of this pack): the pack is complete,
                # as a single run without its checkpoint is.
                return "complete", None, states
            if resume and not any(has_record(seed_run_dir(self.job_dir, s)) for s in seeds):
                raise ConfigError(
                    f"resume=true, but {self.job_dir} holds no pack ({pack_file}, the "
                    "seeds' records): nothing to resume; check the path, or drop resume"
                )
            if any(s.status != "fresh" for s in states):
                raise ConfigError(
                    f"{self.job_dir} holds seeds' checkpoints but no pack checkpoint "
                    f"({pack_file}): the pack cannot be resumed exactly; start it elsewhere"
                )
            return "fresh", None, states
        if not resume:
            raise ConfigError(
                f"{self.job_dir} already holds a pack ({pack_file}): pass resume=true to "
                "continue it, or choose another directory"
            )
        try:
            state = load_checkpoint(pack_path)
        except Exception as err:
            raise ConfigError(str(err)) from None
        differences = config_differences(state["config"], self.config_dict())
        if differences:
            raise ConfigError(
                f"cannot resume the pack in {self.job_dir}: it was trained with another config "
                f"({'; '.join(differences)})"
            )
        done, old, new = int(state["cycle"]), int(state["config"]["cycles"]), int(cfg.cycles)
        if new != old and done >= min(old, new):  # as check_run_dir rules for a single run
            raise ConfigError(
                f"the pack in {self.job_dir} is a run of {old} cycles checkpointed at cycle "
                f"{done}: cycles={new} cannot change it there; start a new pack"
            )
        finished = all(
            saved["stopped"] is not None or is_complete(seed_run_dir(self.job_dir, s))
            for s, saved in zip(seeds, state["members"], strict=True)
        )
        if int(state["cycle"]) >= int(cfg.cycles) and finished:
            return "complete", state, states
        # (A pack killed after its last checkpoint, before every seed's summary, resumes at
        # its end: the seeds' checkpoints and summaries are written then.)
        return "resume", state, states


def _stops(seeds, state, saved_otherwise) -> dict[int, str]:
    """The stopped ``seeds`` (seed -> why): from a pack checkpoint's members where ``state``
    has them, else from ``saved_otherwise()`` (one reason or None per seed)."""
    if state is not None and "members" in state:
        saved = [member["stopped"] for member in state["members"]]
    else:
        saved = saved_otherwise()
    return {s: why for s, why in zip(seeds, saved, strict=True) if why is not None}


def _finished(run_dir) -> bool:
    """A seed whose run trained to its end, or stopped (its summary says why)."""
    if is_complete(run_dir):
        return True
    try:
        return bool((read_summary(run_dir) or {}).get("stopped"))
    except Exception:  # a corrupt summary: not finished (check_run_dir names it)
        return False


def _fit_part(cfg, job_dir: str, overrides, seeds) -> tuple[list[dict], dict[int, str]]:
    """One part of a pack split over processes, in its process: its summaries and stopped seeds."""
    trainer = VarianceTrainer(cfg, job_dir, overrides=overrides, part=seeds)
    if trainer.status == "complete":
        log.info("seeds %d-%d in %s are complete: skipped", seeds[0], seeds[-1], job_dir)
    try:
        return trainer.fit(), trainer.stopped_seeds
    except NonFiniteError:
        if trainer.live:
            raise
        # Every seed of this part stopped, each recorded: the job goes on with the other
        # parts, and fails (as a pack in one process would) through its stopped seeds.
        return [], trainer.stopped_seeds


class PPOTrainer(VarianceTrainer):
    """One seed's trainer: :class:`VarianceTrainer` with ``seeds`` 1 (the name before packs;
    kept for one release)."""

    def __init__(self, cfg, run_dir, overrides=None, run_state=None):
        warnings.warn("PPOTrainer is now VarianceTrainer", DeprecationWarning, stacklevel=2)
        cfg = validate_config(cfg)
        if cfg.seeds != 1:
            cfg = dataclasses.replace(cfg, seeds=1)
        super().__init__(cfg, run_dir, overrides=overrides, run_state=run_state)

    def optimise(self, rollout: TensorDictBase) -> dict[str, float]:
        """The mean of each loss term over the update (one seed's: a dict, as before)."""
        return super().optimise(rollout)[0]

    def evaluate(self) -> dict[str, float]:
        """The evaluation's row (one seed's: a dict, as before)."""
        return super().evaluate()[0]


class PackedPPOTrainer(VarianceTrainer):
    """A pack's trainer: :class:`VarianceTrainer` with ``seeds >= 2`` (the name before one
    trainer held both; kept for one release)."""

    def __init__(self, cfg, job_dir, overrides=None):
        warnings.warn(
            "PackedPPOTrainer is now VarianceTrainer (seeds=K)", DeprecationWarning, stacklevel=2
        )
        cfg = validate_config(cfg)
        if cfg.seeds < 2:
            raise ConfigError(f"a pack has seeds >= 2 (got {cfg.seeds}); seeds=1 is one run")
        super().__init__(cfg, job_dir, overrides=overrides)


__all__ = ["PPOTrainer", "PackedPPOTrainer", "VarianceTrainer"]
