"""Train PPO with a reward-variance variant: ``python examples/train.py variant=evad``.

Hydra composes ``conf/config.yaml``; the run directory (``hydra.run.dir``, or a sweep's job
directory) receives the config, ``metrics.csv``, ``summary.json``, checkpoints, logs and
``learning_curve.png``. In a sweep (``-m``), a job whose ``summary.json`` is complete is
skipped and a job with a checkpoint resumes, so re-running an interrupted sweep with the
same ``hydra.sweep.dir`` finishes it; a failing job writes ``error.txt`` to its directory
and the other jobs go on.
"""

from __future__ import annotations

import logging
import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, open_dict

from torchrl_varcur.trainers import (
    ConfigError,
    NonFiniteError,
    PPOTrainer,
    is_complete,
    register_configs,
)
from torchrl_varcur.trainers.run_dir import clear_error, has_checkpoint, write_error

log = logging.getLogger("train")
register_configs()  # the schema and the variant / form tables, before Hydra composes


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    multirun = HydraConfig.get().mode == RunMode.MULTIRUN
    run_dir = cfg.resume if isinstance(cfg.resume, str) else HydraConfig.get().runtime.output_dir
    if (cfg.resume or multirun) and is_complete(run_dir):
        log.info("%s is complete: skipped", run_dir)
        return None
    if multirun and has_checkpoint(run_dir):
        with open_dict(cfg):
            cfg.resume = True
    try:
        clear_error(run_dir)
        summary = PPOTrainer(cfg, run_dir).fit()
    except BaseException as err:
        write_error(run_dir, err)
        if isinstance(err, (ConfigError, NonFiniteError)) and not multirun:
            log.error("%s", err)
            sys.exit(2 if isinstance(err, ConfigError) else 1)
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


if __name__ == "__main__":
    main()
