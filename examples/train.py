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

from torchrl_varcur.trainers import ConfigError, NonFiniteError, PPOTrainer, register_configs
from torchrl_varcur.trainers.checkpoint import RunDirError
from torchrl_varcur.trainers.run_dir import (
    clear_error,
    discard_attempt,
    has_record,
    restore_hydra_record,
    write_error,
)

log = logging.getLogger("train")
register_configs()  # the schema, the variant / form tables and the resume_dir resolver


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    hydra_cfg = HydraConfig.get()
    multirun = hydra_cfg.mode == RunMode.MULTIRUN
    run_dir = hydra_cfg.runtime.output_dir  # the resume path itself with resume=<run dir>
    had_record = has_record(run_dir)
    if multirun and had_record:
        with open_dict(cfg):
            cfg.resume = True  # a re-run sweep resumes, restarts or skips its jobs
    try:
        if isinstance(cfg.resume, str) and (
            pathlib.Path(cfg.resume).resolve() != pathlib.Path(run_dir).resolve()
        ):
            raise ConfigError(f"resume={cfg.resume} but hydra.run.dir={run_dir}: give one of them")
        trainer = PPOTrainer(cfg, run_dir, overrides=list(hydra_cfg.overrides.task))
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
        return None
    try:
        clear_error(run_dir)
        summary = trainer.fit()
    except BaseException as err:
        write_error(run_dir, err)
        if isinstance(err, (NonFiniteError, RunDirError)):
            return _fail(err, multirun, code=1)
        raise
    log.info(
        "done: best reward %.3f at cycle %d, eval success %.2f, %.0f frames/s -> %s",
        summary["best_reward"],
        summary["best_iteration"],
        summary["final_eval_success"],
        summary["fps"],
        os.path.relpath(run_dir),
    )
    return summary["best_reward"]


def _fail(err: BaseException, multirun: bool, code: int):
    if multirun:
        raise err  # Hydra reports the failed job; the other jobs go on
    log.error("%s", err)
    sys.exit(code)


if __name__ == "__main__":
    main()
