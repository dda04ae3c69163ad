"""One seed's run inside a trainer: its modules, its numbers and its record.

A :class:`SeedRun` is what a single run is and what each seed of a pack is (spec section
12): the config with its own ``seed``, the policy, critic and ``ClipPPOVarianceLoss`` built
from it, the per-cycle metrics, the logger, the provenance of each attempt, and the files of
its run directory (``config.yaml``, ``metrics.csv``, ``summary.json``, ``error.txt``,
``checkpoints/last.pt`` in one format for both). The trainer's loop
(:class:`~torchrl_varcur.trainers.trainer.VarianceTrainer`) drives it; the engine
(:mod:`~torchrl_varcur.trainers.engines`) owns what seeds share (env, optimizer, policy
calls).
"""

from __future__ import annotations

import logging
import math
import os
import pathlib

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase

from torchrl_varcur.errors import NonFiniteError
from torchrl_varcur.records.files import atomic_torch_save, atomic_write_json, atomic_write_text
from torchrl_varcur.records.metrics import MetricsTable, plot_learning_curve
from torchrl_varcur.records.run_dir import (
    CHECKPOINT,
    SUMMARY,
    RunDirState,
    clear_error,
    read_record_config,
    write_error,
)
from torchrl_varcur.trainers.components import EPISODE_REWARD, library_versions, rewrite_csv_scalars
from torchrl_varcur.trainers.outcomes import episode_outcomes, signal_by_place, signal_magnitude
from torchrl_varcur.trainers.provenance import provenance

log = logging.getLogger(__name__)


class SeedRun:
    """One seed's run (module docstring).

    Args:
        cfg: the config with this seed's ``seed``.
        spec: what the variant realises in its form (:func:`~torchrl_varcur.objectives.realise`).
        run_dir: its run directory.
        actor, critic, loss: its modules (the loss holds the value estimator and the signal).
        run_state: what its directory held (:func:`~torchrl_varcur.records.run_dir.check_run_dir`).
        flags: the task's outcome flags (``trapped`` on the decoy tasks, ``touching`` on Push).
        overrides: the job's overrides, kept in ``config.yaml``.
        pack: a pack's seeds and this one's index, kept in ``config.yaml`` (None alone).
        rnd_loss: TorchRL's ``RNDLoss`` of the ``rnd`` variant (trained through the loss).
    """

    #: A loss term this large (the rewards are scaled, the advantages z-scored) means the
    #: run is diverging while staying finite (e.g. ppo.lr=1e3: weights ~1e4, loss_critic ~1e8).
    DIVERGENCE = 1e6

    def __init__(
        self,
        cfg,
        spec,
        run_dir,
        actor,
        critic,
        loss,
        run_state: RunDirState,
        flags,
        *,
        overrides=None,
        pack: dict | None = None,
        rnd_loss=None,
    ):
        self.cfg, self.spec = cfg, spec
        self.run_dir = pathlib.Path(run_dir)
        self.ckpt_path = self.run_dir / CHECKPOINT
        self.summary_path = self.run_dir / SUMMARY
        self.actor, self.critic, self.loss, self.rnd_loss = actor, critic, loss, rnd_loss
        self.run_state = run_state
        self.flags = tuple(flags)
        self.overrides = list(overrides) if overrides is not None else None
        self.pack = pack
        # Gradient norms are clipped per network: one norm over policy, critic and variance
        # network would let the variance network's gradient rescale the policy's.
        self.clip_groups = [list(m.parameters()) for m in self.networks]
        self.metrics = MetricsTable()
        self.cycle, self.frames, self.wall_time = 0, 0, 0.0
        self.logger = None
        self.attempts: list[dict] = []  # provenance() of each attempt that trained the run
        self.warnings: list[str] = []  # what a finite but diverging run looked like
        self.stopped: str | None = None  # why it stopped (a non-finite loss, ...)

    @property
    def networks(self) -> list[torch.nn.Module]:
        """Policy, critic and (where the signal has one) variance network: the groups whose
        gradient norms are clipped separately."""
        return [m for m in (self.actor, self.critic, self.loss.variance_network) if m is not None]

    @property
    def eval_keys(self) -> list[str]:
        """What an evaluation reports: ``eval_return``, ``eval_success`` and the task's own
        outcomes (``eval_trapped`` on the decoy tasks; ``eval_touch_rate``,
        ``eval_cube_moved`` on Push)."""
        keys = ["eval_return", "eval_success"]
        if "trapped" in self.flags:
            keys.append("eval_trapped")
        if "touching" in self.flags:
            keys += ["eval_touch_rate", "eval_cube_moved"]
        return keys

    # ---- the record ---------------------------------------------------------------------
    def config_dict(self) -> dict:
        """The run's config as plain values (choices as strings)."""
        return OmegaConf.to_container(OmegaConf.structured(self.cfg), enum_to_str=True)

    def config_yaml(self) -> str:
        """``config.yaml``: the config, what it realised (``realised``: the variant and form as
        computed, and the labels the run is filed under), the job's overrides and, in a pack,
        the pack's seeds and this one's index (``pack``)."""
        record = {**self.config_dict(), "realised": self.spec.to_dict()}
        if self.overrides is not None:
            record["overrides"] = self.overrides
        if self.pack is not None:
            record["pack"] = self.pack
        return OmegaConf.to_yaml(OmegaConf.create(record))

    def begin_attempt(self, state: dict | None) -> None:
        """Take the directory for this attempt: ``config.yaml`` (a resumed run keeps its
        record's overrides, its identity), the attempt's provenance, no old ``error.txt``, the
        logger (restored from ``state``, this seed's part of the checkpoint)."""
        if state is not None:
            record = read_record_config(self.run_dir) or {}
            self.overrides = record.get("overrides", self.overrides)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.run_dir / "config.yaml", self.config_yaml())
        self.attempts.append(provenance(self.cfg, self.cycle))
        clear_error(self.run_dir)
        self.logger = self.make_logger(state)

    def make_logger(self, state):
        """TorchRL's logger of ``logger.backend`` in ``<run_dir>/logs`` (None for ``none``),
        restored from ``state``'s ``logger``."""
        backend = self.cfg.logger.backend.value
        if backend == "none":
            return None
        from torchrl.record.loggers import get_logger

        kwargs = {}
        if backend == "wandb":
            # W&B keeps a cache and a config directory under $HOME by default; keep them in
            # the run directory (a user's own WANDB_* settings win).
            for var in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):
                os.environ.setdefault(var, str(self.run_dir / "logs" / "wandb-home" / var.lower()))
            kwargs["wandb_kwargs"] = {
                "project": self.cfg.logger.project,
                "mode": "offline" if self.cfg.logger.offline else "online",
                "dir": str(self.run_dir / "logs"),
            }
        logger_state = state.get("logger") if state is not None else None
        if logger_state is not None and "log_dir" in logger_state:
            # TorchRL keeps the absolute log_dir: a moved or copied run logs in its own.
            logger_state = {**logger_state, "log_dir": str(self.run_dir / "logs")}
        name = f"{self.spec.variant}_{self.cfg.env.name}_s{self.cfg.seed}"
        logger = get_logger(
            backend, str(self.run_dir / "logs"), name, state_dict=logger_state, **kwargs
        )
        if backend == "csv" and logger_state is not None:
            rewrite_csv_scalars(logger)
        return logger

    # ---- one cycle ----------------------------------------------------------------------
    def cycle_row(self, rollout: TensorDictBase, losses: dict, timings) -> dict:
        """The cycle's row of ``metrics.csv`` (before any evaluation): frames, wall time, the
        cycle reward and episodes' outcomes, the signal by place, the losses."""
        done = rollout.get(("next", "done"))[..., 0]
        returns = rollout.get(("next", EPISODE_REWARD))[..., 0][done]
        collect, estimate, update = timings
        row = {
            "cycle": self.cycle,
            "frames": self.frames,
            "wall_time": self.wall_time,
            "fps": rollout.numel() / max(collect + estimate + update, 1e-9),
            "cycle_reward": returns.mean().item() if returns.numel() else math.nan,
            "episodes": int(returns.numel()),
            "time_collect": collect,
            "time_estimate": estimate,
            "time_update": update,
        }
        # The completed episodes' outcomes (Push: touch_rate, cube_moved, spec section 11).
        names = {"success": "cycle_success", "trapped": "cycle_trapped"}
        row.update({names.get(k, k): v for k, v in episode_outcomes(rollout).items()})
        row.update(signal_by_place(rollout))  # decoy tasks: the signal at decoy, goal, elsewhere
        row.update(signal_magnitude(rollout))  # bonus_norm: |sigma_hat| before and after it
        row.update(losses)
        self._check_divergence(row)
        for key in self.eval_keys:
            row.setdefault(key, math.nan)
        return row

    def record_row(self, row: dict) -> None:
        """Append ``row`` to the metrics (``metrics.csv``, atomically) and the logger."""
        self.metrics.append(row)
        self.metrics.write(self.run_dir / "metrics.csv")
        if self.logger is None:
            return
        for key, value in row.items():
            if key != "cycle" and isinstance(value, (int, float)) and math.isfinite(value):
                self.logger.log_scalar(key, value, step=row["frames"])

    def _check_divergence(self, row: dict) -> None:
        for key, value in row.items():
            if key.startswith("loss_") and abs(value) > self.DIVERGENCE and not self.warnings:
                message = (
                    f"cycle {row['cycle']}: {key} = {value:.3g} (> {self.DIVERGENCE:g}): the "
                    "run is diverging (too large a learning rate?)"
                )
                log.warning("%s: %s", self.run_dir, message)
                self.warnings.append(message)

    def nonfinite_message(self, what: str) -> str:
        """``cycle <k>: non-finite <what>; stopping (last good checkpoint: <path>)``."""
        where = self.ckpt_path if self.ckpt_path.exists() else "none yet"
        return f"cycle {self.cycle}: non-finite {what}; stopping (last good checkpoint: {where})"

    def check_finite_rollout(self, rollout: TensorDictBase) -> None:
        """Raise :class:`NonFiniteError` naming the first non-finite entry of ``rollout``."""
        for key, value in rollout.items(True, True):
            if value.is_floating_point() and not torch.isfinite(value).all():
                raise NonFiniteError(self.nonfinite_message(f"rollout entry {key!r}"))

    # ---- its end ------------------------------------------------------------------------
    def record_stop(self, err: BaseException) -> None:
        """The run stopped: ``error.txt`` and ``summary.json`` (``complete: false``,
        ``stopped``: why and at which cycle); its last good checkpoint stays."""
        self.stopped = str(err)
        write_error(self.run_dir, err)
        cfg = self.cfg
        atomic_write_json(
            self.summary_path,
            {
                "complete": False,
                "stopped": str(err),
                "cycle": self.cycle,
                "variant": self.spec.variant,
                "form": self.spec.form,
                "env": cfg.env.label(),
                "seed": cfg.seed,
                "warnings": self.warnings,
                "provenance": self.attempts,
            },
        )

    def finish(self) -> dict:
        """``summary.json`` (atomically) and the learning curve of a run that trained to its end."""
        best_reward, best_iteration = self.metrics.best()
        final_eval = {f"final_{k}": v for k, v in self.metrics.last_eval(self.eval_keys).items()}
        cfg = self.cfg
        summary = {
            "complete": True,
            "variant": self.spec.variant,
            "form": self.spec.form,
            "realised": self.spec.to_dict(),
            "env": cfg.env.label(),  # the name, with decoy keys that differ from the defaults
            "ppo": cfg.ppo.name,
            "seed": cfg.seed,
            "cycles": cfg.cycles,
            "frames": self.frames,
            "wall_time": self.wall_time,
            "fps": self.frames / max(self.wall_time, 1e-9),
            "best_reward": best_reward,
            "best_iteration": best_iteration,
            **final_eval,  # final_eval_return, final_eval_success, and the task's outcomes
            "versions": library_versions(),
            "provenance": self.attempts,  # the code and machine of every attempt
            "warnings": self.warnings,  # e.g. a diverging loss
        }
        plot_learning_curve(
            self.metrics.rows,
            self.run_dir / "learning_curve.png",
            f"{self.spec.variant} on {cfg.env.name}, seed {cfg.seed}",
        )
        atomic_write_json(self.summary_path, summary)
        return summary

    # ---- its checkpoint (one format, alone or packed) -------------------------------------
    def own_state(self) -> dict:
        """What this run holds of its own: its loss (networks, signal, running statistics),
        frames, metrics, logger, attempts, warnings and whether it stopped."""
        return {
            "loss": self.loss.state_dict(),
            "frames": self.frames,
            "metrics": self.metrics.rows,
            "logger": self.logger.state_dict()
            if self.logger is not None and hasattr(self.logger, "state_dict")
            else None,
            "stopped": self.stopped,
            "attempts": self.attempts,
            "warnings": self.warnings,
        }

    def state(self, shared: dict) -> dict:
        """``checkpoints/last.pt``'s content: :meth:`own_state` plus ``shared``, its part of
        what the engine holds (``optimizer``, ``env_transform``, ``env_random``,
        ``eval_random``, ``torch_rng``: its random stream)."""
        return {
            "cycle": self.cycle,
            "wall_time": self.wall_time,
            **self.own_state(),
            **shared,
            "config": self.config_dict(),
            "versions": library_versions(),
        }

    def restore(self, state: dict) -> None:
        """This run's own state from its checkpoint (or its entry of a pack's)."""
        self.loss.load_state_dict(state["loss"])
        self.metrics = MetricsTable(state["metrics"])
        self.frames = state["frames"]
        self.stopped = state.get("stopped")
        self.attempts = list(state.get("attempts", []))  # none in records made before them
        self.warnings = list(state.get("warnings", []))

    def save_checkpoint(self, shared: dict) -> None:
        """``checkpoints/last.pt``, atomically (a crash keeps the previous one)."""
        atomic_torch_save(self.state(shared), self.ckpt_path)


__all__ = ["SeedRun"]
