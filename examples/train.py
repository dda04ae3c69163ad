"""Train PPO with a reward-variance variant: ``python examples/train.py variant=evad``.

Hydra composes ``conf/config.yaml``; the run directory (``hydra.run.dir``) receives the
config, ``metrics.csv``, ``summary.json``, checkpoints, logs and ``learning_curve.png``.
"""

from __future__ import annotations

import logging
import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_varcur.trainers import ConfigError, NonFiniteError, PPOTrainer, is_complete

log = logging.getLogger("train")


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    run_dir = cfg.resume if isinstance(cfg.resume, str) else HydraConfig.get().runtime.output_dir
    if cfg.resume and is_complete(run_dir):
        log.info("%s is complete: nothing to do", run_dir)
        return 0.0
    try:
        summary = PPOTrainer(cfg, run_dir).fit()
    except (ConfigError, NonFiniteError) as err:
        log.error("%s", err)
        sys.exit(2 if isinstance(err, ConfigError) else 1)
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
