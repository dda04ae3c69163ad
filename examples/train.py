"""Train PPO with a reward-variance variant: ``python examples/train.py variant=evad``.

Hydra composes ``conf/config.yaml``; the run directory (``hydra.run.dir``, ``resume=<run
dir>``, or a sweep's job directory) receives the config, ``metrics.csv``, ``summary.json``,
checkpoints, logs and ``learning_curve.png``. Before any env is built the attempt is checked
against the directory's record: a fresh run needs an empty directory; ``resume=true`` needs a
checkpoint trained with the same number-changing config (the differing keys are named).
A refused attempt leaves the record as it was. In a sweep (``-m``), a complete job is
skipped and a job with a checkpoint resumes, so re-running an interrupted sweep with the
same ``hydra.sweep.dir`` finishes it; a failing job writes ``error.txt`` to its directory and
the other jobs go on.

``seeds=K`` (K > 1) trains seeds ``seed .. seed + K - 1`` as one pack in this process, each in
its own run directory ``seed=<s>/`` under the job's (spec section 12); ``processes=P`` splits
the pack into P parts, one process each (the same numbers, both cores busy). One trainer,
``VarianceTrainer``, runs all three.
"""

from __future__ import annotations

import logging
import os
import pathlib
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, open_dict

from torchrl_varcur.errors import DivergenceError
from torchrl_varcur.records.files import RunDirError
from torchrl_varcur.records.run_dir import (
    clear_error,
    discard_attempt,
    has_record,
    holds_pack,
    read_summary,
    remember_hydra_files,
    restore_hydra_record,
    write_error,
)
from torchrl_varcur.trainers import ConfigError, NonFiniteError, VarianceTrainer, register_configs
from torchrl_varcur.trainers.cli import quote_path_overrides, unwritable_output

log = logging.getLogger("train")
register_configs()  # the schema, the variant / form tables and the resume_dir resolver


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    hydra_cfg = HydraConfig.get()
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    run_dir = hydra_cfg.runtime.output_dir  # the resume path itself with resume=<run dir>
    packed = int(cfg.get("seeds", 1)) > 1
    # A single run's record or a pack's: either makes a refused attempt restore, not discard.
    had_record = has_record(run_dir) or holds_pack(run_dir)
    if multirun and had_record:
        with open_dict(cfg):
            cfg.resume = True  # a re-run sweep resumes, restarts or skips its jobs
    try:
        if isinstance(cfg.resume, str) and (
            pathlib.Path(cfg.resume).resolve() != pathlib.Path(run_dir).resolve()
        ):
            raise ConfigError(f"resume={cfg.resume} but hydra.run.dir={run_dir}: give one of them")
        trainer = VarianceTrainer(cfg, run_dir, overrides=list(hydra_cfg.overrides.task))
    except (ConfigError, RunDirError) as err:  # refused before any work
        if had_record:
            restore_hydra_record(run_dir)  # Hydra wrote this attempt's .hydra/ over the run's
        elif multirun:
            write_error(run_dir, err)  # a sweep job's own failure: the analysis lists it
        else:
            discard_attempt(run_dir)  # nothing of a refused single run is left behind
        return _fail(err, multirun, code=2)
    except BaseException as err:  # building the envs or networks failed
        if not had_record:
            write_error(run_dir, err)
        raise
    if trainer.run_state.status == "complete":
        log.info("%s is complete: skipped", run_dir)
        restore_hydra_record(run_dir)  # .hydra/ says what made the run, not this re-run
        if packed:
            _stopped(trainer, multirun)
        return _diverged(trainer, multirun)
    remember_hydra_files(run_dir)  # this attempt trains: its .hydra/ is the run's now
    try:
        clear_error(run_dir)
        summary = trainer.fit()
    except BaseException as err:
        write_error(run_dir, err)
        if isinstance(err, (NonFiniteError, RunDirError)):
            return _fail(err, multirun, code=1)
        raise
    if packed:
        mean_best = _report_pack(trainer, summary)
        _stopped(trainer, multirun)  # fails the job if a seed stopped
        _diverged(trainer, multirun)
        return mean_best
    _diverged(trainer, multirun)
    log.info(
        "done: best reward %.3f at cycle %d, eval success %.2f, %.0f frames/s -> %s",
        summary["best_reward"],
        summary["best_iteration"],
        summary["final_eval_success"],
        summary["fps"],
        os.path.relpath(run_dir),
    )
    return summary["best_reward"]


def _report_pack(trainer, summaries: list[dict]) -> float:
    for summary in summaries:
        log.info(
            "seed %d: best reward %.3f at cycle %d, eval success %.2f",
            summary["seed"],
            summary["best_reward"],
            summary["best_iteration"],
            summary["final_eval_success"],
        )
    log.info("done: %d seeds -> %s", len(summaries), os.path.relpath(trainer.job_dir))
    return sum(s["best_reward"] for s in summaries) / max(len(summaries), 1)


def _stopped(trainer, multirun: bool) -> None:
    """A pack whose seeds all finished returns; one with a stopped seed fails (exit code 1,
    or a failed sweep job), naming each stopped seed: in this attempt or an earlier one."""
    stopped = trainer.stopped_seeds
    if not stopped:
        return None
    what = "; ".join(f"seed {s}: {why}" for s, why in stopped.items())
    return _fail(
        NonFiniteError(f"{len(stopped)} seed(s) of the pack stopped ({what})"), multirun, 1
    )


def _diverged(trainer, multirun: bool) -> None:
    """A run (or a pack's seed) that trained to its end while diverging fails the job (exit
    code 1), now and on every re-run: its summary's ``warnings`` say what."""
    warned = {}
    for seed, run_dir in trainer.run_dirs.items():
        summary = read_summary(run_dir) or {}
        if summary.get("warnings"):
            warned[seed] = summary["warnings"][0]
    if not warned:
        return None
    what = "; ".join(f"seed {s}: {why}" for s, why in warned.items())
    return _fail(DivergenceError(f"diverged ({what})"), multirun, 1)


def _fail(err: BaseException, multirun: bool, code: int):
    if multirun:
        raise err  # Hydra reports the failed job; the other jobs go on
    log.error("%s", err)
    sys.exit(code)


if __name__ == "__main__":
    sys.argv = quote_path_overrides(sys.argv)  # run directories named key=value (sweep jobs)
    problem = unwritable_output(sys.argv[1:])
    if problem is not None:  # before Hydra opens its log file there
        sys.exit(f"error: {problem}")
    main()
