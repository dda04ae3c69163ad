"""The PPO trainer: collect, estimate (GAE + variance), optimise, evaluate, checkpoint.

The loop in :meth:`PPOTrainer.fit` reads top to bottom like a single-file PPO; the pieces are
TorchRL's (collector, GAE, ClipPPOLoss through ClipPPOVarianceLoss, transforms, loggers).
The variance term enters in :meth:`PPOTrainer.estimate` (``loss.value_estimator``: GAE and
the signal, once per rollout) and inside ``ClipPPOVarianceLoss`` (where it meets the
advantage).
"""

from __future__ import annotations

import logging
import math
import os
import pathlib
import time
import warnings

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.objectives import ValueEstimators

from torchrl_varcur.envs.suite import EPISODE_STEPS
from torchrl_varcur.envs.transforms import RunningObservationNorm
from torchrl_varcur.errors import NonFiniteError
from torchrl_varcur.modules import make_actor, make_critic
from torchrl_varcur.objectives import ClipPPOVarianceLoss, realise
from torchrl_varcur.objectives.variants import Signal
from torchrl_varcur.records.files import (
    CheckpointError,
    atomic_torch_save,
    atomic_write_json,
    atomic_write_text,
    load_checkpoint,
)
from torchrl_varcur.records.metrics import MetricsTable, plot_learning_curve
from torchrl_varcur.records.run_dir import (
    RunDirState,
    check_run_dir,
    is_complete,
    read_record_config,
    read_summary,
)
from torchrl_varcur.trainers.config import validate_config
from torchrl_varcur.trainers.env_factory import (
    EPISODE_REWARD,
    POLICY_INPUT,
    RAW_POLICY_INPUT,
    find_transform,
    make_transformed_env,
)
from torchrl_varcur.trainers.outcomes import episode_outcomes, signal_by_place
from torchrl_varcur.trainers.provenance import provenance
from torchrl_varcur.trainers.schema import TrainConfig
from torchrl_varcur.variance.rnd import make_rnd

log = logging.getLogger(__name__)

# The evaluation env draws its episodes from a stream of its own, apart from training's.
_EVAL_SEED_OFFSET = 1_000_003


def make_collector(cfg: TrainConfig, env, policy, frames_per_batch: int) -> Collector:
    """TorchRL's ``Collector`` of a trainer: endless, ``frames_per_batch`` per rollout, reset
    per cycle as the config says."""
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        reset_at_each_iter=cfg.ppo.reset_per_cycle,
        auto_register_policy_transforms=False,
        # Nothing reads ("collector", "traj_ids"): not tracking them saves ~3% of a rollout.
        track_traj_ids=False,
    )


def train_cycle(trainer, batches) -> tuple[TensorDictBase, dict, tuple[float, float, float]]:
    """One cycle of a trainer (a run or a pack): collect, check, update the normaliser,
    estimate, optimise. Returns the estimated rollout, the losses and the seconds spent
    collecting, estimating and updating."""
    t0 = time.perf_counter()
    rollout = next(batches)
    t1 = time.perf_counter()
    trainer._check_finite_rollout(rollout)
    trainer.update_normaliser(rollout)
    rollout = trainer.estimate(rollout)
    t2 = time.perf_counter()
    losses = trainer.optimise(rollout)
    t3 = time.perf_counter()
    return rollout, losses, (t1 - t0, t2 - t1, t3 - t2)


def env_options(cfg: TrainConfig, reward_scaling: bool) -> dict:
    """:func:`make_transformed_env`'s options for a config's env (training's scales rewards)."""
    ppo = cfg.ppo
    return {
        "obs_norm": ppo.obs_norm,
        "reward_scaling": reward_scaling,
        "gamma": ppo.gamma,
        "num_threads": cfg.env.num_threads,
        "obs_norm_every_step": ppo.obs_norm_every_step,
        "obs_norm_raw_reset": ppo.obs_norm_raw_reset,
        "task_kwargs": cfg.env.task_kwargs(),
    }


def make_eval_env(cfg: TrainConfig, num_episodes: int, seed: int | None, pack=None):
    """An evaluation env: training's transforms but no reward scaling, its normaliser frozen
    (it follows training's statistics, never its own episodes); ``pack``: a pack's,
    ``[K, num_episodes]`` (:func:`make_transformed_env`)."""
    env = make_transformed_env(
        cfg.env.name.value, num_episodes, seed, pack=pack, **env_options(cfg, False)
    )
    norm = find_transform(env, RunningObservationNorm)
    if norm is not None:
        norm.frozen = True
    env.reset()  # initialises its normaliser, loaded from training's at each evaluation
    return env


def deterministic_rollout(env, train_env, policy, eval_action: str, callback=None):
    """One episode per copy of ``env`` acting with ``policy``'s mode (``eval_action="mode"``)
    or mean, its normaliser loaded from ``train_env``'s (frozen); ``callback(env, td)`` runs
    after every step (``EnvBase.rollout``'s callback)."""
    train_norm = find_transform(train_env, RunningObservationNorm)
    if train_norm is not None:
        find_transform(env, RunningObservationNorm).copy_stats_from(train_norm)
    exploration = ExplorationType.MODE if eval_action == "mode" else ExplorationType.DETERMINISTIC
    with torch.no_grad(), set_exploration_type(exploration):
        return env.rollout(EPISODE_STEPS, policy, break_when_any_done=False, callback=callback)


def evaluation_row(td: TensorDictBase) -> dict[str, float]:
    """An evaluation rollout ``[episodes, steps]``'s mean raw return (``eval_return``) and
    outcomes (``eval_success``, ...: :func:`episode_outcomes`)."""
    episode_return = td.get(("next", EPISODE_REWARD))[:, -1].mean().item()
    return {"eval_return": episode_return, **episode_outcomes(td, prefix="eval_")}


def library_versions() -> dict[str, str]:
    """Versions of the libraries that shape a result."""
    import mujoco
    import tensordict
    import torchrl

    import torchrl_varcur

    return {
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "torchrl_varcur": torchrl_varcur.__version__,
    }


def build_modules(cfg: TrainConfig, spec, in_features: int, action_spec, *, rnd_loss=None):
    """``(actor, critic, loss)`` of a run, drawn from torch's global stream as it stands (a
    run seeds it with its seed first): the policy, the critic and ``ClipPPOVarianceLoss``
    with its value estimator (GAE and the variance step)."""
    ppo = cfg.ppo
    actor = make_actor(
        [POLICY_INPUT],
        in_features,
        action_spec,
        policy=ppo.policy.value,
        num_cells=ppo.num_cells,
        out_gain=ppo.policy_out_gain,
    )
    critic = make_critic([POLICY_INPUT], in_features, num_cells=ppo.num_cells)
    loss = ClipPPOVarianceLoss.from_spec(
        spec,
        actor,
        critic,
        lmbda=ppo.lmbda,
        kappa=ppo.kappa,
        seed=cfg.seed,
        in_features=in_features,
        num_cells=ppo.num_cells,
        gamma=ppo.gamma,
        rnd_loss=rnd_loss,
        # No entropy term to compute where c2 = 0 (spec section 6).
        entropy_bonus=spec.entropy_coeff > 0,
        clip_epsilon=ppo.clip_epsilon,
        # AngoraPy's value loss is c1 * 0.5 * (V - target)^2; TorchRL's "l2" is (V - target)^2.
        critic_coeff=0.5 * ppo.critic_coeff,
        loss_critic_type="l2",
        clip_value=ppo.clip_value,
        normalize_advantage=False,
        # Plain modules rather than functional parameter copies: ~20% less per minibatch.
        functional=False,
    )
    # GAE with the variance step around it; advantages z-scored per rollout
    # (average_gae), not per minibatch (spec section 7), or per worker as AngoraPy did.
    per_worker = ppo.normalize_advantage and ppo.advantage_norm_scope == "worker"
    loss.make_value_estimator(
        ValueEstimators.GAE,
        gamma=ppo.gamma,
        lmbda=ppo.lmbda,
        average_gae=ppo.normalize_advantage and not per_worker,
        standardize_exclude_dims=(0,) if per_worker else None,  # [workers, time]
    )
    return actor, critic, loss


class PPOTrainer:
    """PPO with a reward-variance variant on a Panda task, writing everything to ``run_dir``.

    Args:
        cfg: the composed Hydra config (``conf/config.yaml``), a plain mapping of the same
            keys, or a :class:`~torchrl_varcur.trainers.schema.TrainConfig`; validated first.
        run_dir: where the config, ``metrics.csv``, ``summary.json``, checkpoints, logs and
            the learning-curve PNG go. Nothing is written elsewhere.
        overrides: the job's command-line overrides, kept in the run's ``config.yaml``.

    Before any env is built, the config is validated and the run directory checked
    (:func:`~torchrl_varcur.records.run_dir.check_run_dir`): a resume must have the
    checkpoint's config, a fresh run an empty directory.
    """

    def __init__(
        self,
        cfg: DictConfig | TrainConfig,
        run_dir,
        overrides=None,
        run_state: RunDirState | None = None,
    ):
        self.cfg = cfg = validate_config(cfg)
        self.spec = realise(cfg.variant, cfg.form)
        self.run_dir = pathlib.Path(run_dir)
        self.ckpt_path = self.run_dir / "checkpoints" / "last.pt"
        self.summary_path = self.run_dir / "summary.json"
        self.overrides = list(overrides) if overrides is not None else None
        self.run_state: RunDirState = run_state or check_run_dir(
            self.run_dir, self.config_dict(), bool(cfg.resume)
        )
        ppo = cfg.ppo
        self.frames_per_cycle = ppo.frames_per_cycle
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        self.env = make_transformed_env(
            cfg.env.name.value, cfg.num_envs, cfg.seed, **env_options(cfg, ppo.reward_scaling)
        )
        self.eval_env = self.make_eval_env(cfg.eval_episodes, cfg.seed + _EVAL_SEED_OFFSET)
        in_features = self.env.observation_spec[POLICY_INPUT].shape[-1]
        self.rnd_loss = None
        if self.spec.signal == Signal.rnd:
            # TorchRL's RNDTransform writes ("next", "intrinsic_reward") at every training
            # step (from the raw policy input: it normalises with statistics of its own);
            # its RNDLoss, sharing the networks, trains the predictor (loss_variance_net).
            rnd_transform, self.rnd_loss = make_rnd(
                RAW_POLICY_INPUT if ppo.obs_norm else POLICY_INPUT,
                in_features,
                num_cells=ppo.num_cells,
                seed=cfg.seed,
            )
            self.env.append_transform(rnd_transform)
        self.actor, self.critic, self.loss = build_modules(
            cfg, self.spec, in_features, self.env.action_spec, rnd_loss=self.rnd_loss
        )
        # fused: one kernel per update step instead of a dozen ops per parameter (~10% of a
        # 64-sample minibatch's update); Adam's arithmetic to the last bit or so.
        self.optim = torch.optim.Adam(
            self.loss.parameters(), lr=ppo.lr, eps=ppo.adam_eps, fused=True
        )
        # Gradient norms are clipped per network: one norm over policy, critic and variance
        # network would let the variance network's gradient rescale the policy's.
        self.clip_groups = [list(m.parameters()) for m in self.networks]
        self.metrics = MetricsTable()
        self.cycle, self.frames, self.wall_time = 0, 0, 0.0
        self.logger = None
        self.attempts: list[dict] = []  # provenance() of each attempt that trained the run
        self.warnings: list[str] = []  # what a finite but diverging run looked like

    @classmethod
    def from_checkpoint(cls, path) -> PPOTrainer:
        """A trainer restored from ``checkpoints/last.pt`` (its run directory is the parent's parent)."""
        path = pathlib.Path(path)
        state = load_checkpoint(path)  # a clear error for a missing or corrupt file
        if "members" in state:
            raise CheckpointError(
                f"{path} is a pack's checkpoint (seeds={len(state['members'])}): load one "
                "seed's own, <job dir>/seed=<s>/checkpoints/last.pt, or resume the pack with "
                "resume=true on its job directory"
            )
        cfg = dict(state["config"], resume=True)
        trainer = cls(cfg, path.parent.parent, run_state=RunDirState("resume", state))
        trainer._restore(state)
        return trainer

    def make_eval_env(self, num_episodes: int, seed: int | None, pack=None):
        """An evaluation env of this run's config (:func:`make_eval_env`)."""
        return make_eval_env(self.cfg, num_episodes, seed, pack=pack)

    @property
    def networks(self) -> list[torch.nn.Module]:
        """Policy, critic and (where the signal has one) variance network: the groups whose
        gradient norms are clipped separately."""
        return [m for m in (self.actor, self.critic, self.loss.variance_network) if m is not None]

    # ---- the loop -----------------------------------------------------------------------
    def fit(self) -> dict:
        """Train ``cfg.cycles`` cycles (from the last checkpoint when resuming); returns the summary."""
        cfg = self.cfg
        if self.run_state.status == "complete":
            log.info("%s is complete: nothing to train", self.run_dir)
            return read_summary(self.run_dir)
        state = self.run_state.checkpoint
        if state is not None:
            # The run's identity (its job's overrides) is the record's, not this attempt's.
            record = read_record_config(self.run_dir) or {}
            self.overrides = record.get("overrides", self.overrides)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.run_dir / "config.yaml", self.config_yaml())
        if state is None:
            # Sampling draws from torch's global stream: seed it here, so that a trainer's
            # run does not depend on what ran in this process since its construction.
            torch.manual_seed(cfg.seed)
        collector = make_collector(cfg, self.env, self.actor, self.frames_per_cycle)
        # Restore after the collector's own first reset, so the next cycle starts exactly
        # where the checkpointed run would have.
        if state is not None:
            self._restore(state)
            log.info("resumed %s at cycle %d (%d frames)", self.run_dir, self.cycle, self.frames)
        self.attempts.append(provenance(cfg, self.cycle))
        self.logger = self._make_logger(state)
        progress = _progress(cfg, self.cycle)
        started = time.perf_counter() - self.wall_time
        batches = iter(collector)
        try:
            while self.cycle < cfg.cycles:
                try:
                    rollout, losses, timings = train_cycle(self, batches)
                except NonFiniteError as err:
                    self.record_stop(err)
                    raise
                self.frames += rollout.numel()
                self.wall_time = time.perf_counter() - started
                row = self._cycle_row(rollout, losses, timings=timings)
                self.cycle += 1
                final = self.cycle == cfg.cycles
                if final or self.cycle % cfg.eval_every == 0:
                    row.update(self.evaluate())
                self.metrics.append(row)
                self.metrics.write(self.run_dir / "metrics.csv")
                self._log_row(row)
                if final or self.cycle % cfg.checkpoint_every == 0:
                    self.save_checkpoint()
                progress.update(1)
                progress.set_postfix(
                    fps=f"{row['fps']:.0f}",
                    reward=f"{row['cycle_reward']:.2f}",
                    success=_fmt(row["eval_success"]),
                )
        finally:
            progress.close()
            collector.shutdown()
        return self._finish()

    def update_normaliser(self, rollout: TensorDictBase) -> None:
        """Merge the rollout's raw policy inputs into the running normaliser (for the next cycle)."""
        norm = find_transform(self.env, RunningObservationNorm)
        if norm is not None and not norm.update_every_step:
            norm.update(rollout.get(RAW_POLICY_INPUT))

    def estimate(self, rollout: TensorDictBase) -> TensorDictBase:
        """Once per rollout: the advantage (GAE) and the variance signal ``sigma_hat``, in the
        order the form needs (:class:`~torchrl_varcur.objectives.VarianceValueEstimator`),
        written into ``rollout``, which is returned."""
        return self.loss.value_estimator(rollout)

    def optimise(self, rollout: TensorDictBase) -> dict[str, float]:
        """``epochs`` passes of shuffled minibatches through the loss; mean of each term."""
        ppo = self.cfg.ppo
        flat = rollout.reshape(-1).select(*self.loss.in_keys, strict=False)
        sums: dict[str, float] = {}
        count = 0
        for _ in range(ppo.epochs):
            # Shuffle with torch's global generator: checkpointed, so a resumed run repeats it.
            # One gather per epoch; the minibatches are then views of consecutive slices.
            shuffled = flat[torch.randperm(flat.numel())]
            for batch in shuffled.split(ppo.minibatch_size):
                terms = self.loss(batch)
                loss_terms = {k: v for k, v in terms.items() if k.startswith("loss_")}
                total = sum(loss_terms.values())
                if not torch.isfinite(total).all():  # a non-finite term makes the sum so
                    bad = (
                        f"loss term {k!r}" for k, v in loss_terms.items() if not v.isfinite().all()
                    )
                    raise NonFiniteError(
                        self._nonfinite_message(next(bad, "sum of the loss terms"))
                    )
                self.optim.zero_grad(set_to_none=True)
                total.backward()
                if ppo.max_grad_norm is not None:
                    for group in self.clip_groups:
                        torch.nn.utils.clip_grad_norm_(group, ppo.max_grad_norm)
                self.optim.step()
                for key, value in terms.items():
                    sums[key] = sums.get(key, 0.0) + float(value.detach().mean())
                count += 1
        for name, p in self.loss.named_parameters():
            if not torch.isfinite(p).all():
                raise NonFiniteError(self._nonfinite_message(f"parameter {name!r}"))
        return {k: v / count for k, v in sums.items()}

    @property
    def eval_keys(self) -> list[str]:
        """What an evaluation reports: ``eval_return``, ``eval_success`` and the task's own
        outcomes (``eval_trapped`` on the decoy tasks; ``eval_touch_rate``,
        ``eval_cube_moved`` on Push)."""
        flags = self.env.base_env.tasks[0].flags
        keys = ["eval_return", "eval_success"]
        if "trapped" in flags:
            keys.append("eval_trapped")
        if "touching" in flags:
            keys += ["eval_touch_rate", "eval_cube_moved"]
        return keys

    def evaluate(self) -> dict[str, float]:
        """Deterministic policy on ``eval_episodes`` fresh episodes: mean raw return, success
        rate and the task's outcomes (:attr:`eval_keys`, :func:`episode_outcomes`)."""
        return evaluation_row(self.evaluation_rollout(self.eval_env))

    def evaluation_rollout(self, env, callback=None) -> TensorDictBase:
        """One episode per copy of ``env`` with the deterministic policy and training's frozen normaliser.

        ``callback(env, td)`` runs after every step (``EnvBase.rollout``'s callback).
        """
        return deterministic_rollout(
            env, self.env, self.actor, self.cfg.ppo.eval_action, callback=callback
        )

    # ---- metrics, checkpoints -------------------------------------------------------------
    def _cycle_row(self, rollout, losses, timings) -> dict:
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
        row.update(losses)
        self._check_divergence(row)
        for key in self.eval_keys:
            row.setdefault(key, math.nan)
        return row

    #: A loss term this large (the rewards are scaled, the advantages z-scored) means the
    #: run is diverging while staying finite (e.g. ppo.lr=1e3: weights ~1e4, loss_critic ~1e8).
    DIVERGENCE = 1e6

    def _check_divergence(self, row: dict) -> None:
        for key, value in row.items():
            if key.startswith("loss_") and abs(value) > self.DIVERGENCE and not self.warnings:
                message = (
                    f"cycle {row['cycle']}: {key} = {value:.3g} (> {self.DIVERGENCE:g}): the "
                    "run is diverging (too large a learning rate?)"
                )
                log.warning("%s: %s", self.run_dir, message)
                self.warnings.append(message)

    def record_stop(self, err: BaseException) -> None:
        """``summary.json`` of a run that stopped (``complete: false``, ``stopped``: why and
        at which cycle), beside its ``error.txt``; its last good checkpoint stays."""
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

    def _state(self) -> dict:
        return {
            "warnings": self.warnings,
            "cycle": self.cycle,
            "frames": self.frames,
            "wall_time": self.wall_time,
            "loss": self.loss.state_dict(),
            **self._env_and_optimizer_state(),
            "torch_rng": torch.get_rng_state(),
            "metrics": self.metrics.rows,
            "logger": self.logger.state_dict()
            if self.logger is not None and hasattr(self.logger, "state_dict")
            else None,
            "config": self.config_dict(),
            "versions": library_versions(),
            "attempts": self.attempts,
        }

    def _env_and_optimizer_state(self) -> dict:
        return {
            "optimizer": self.optim.state_dict(),
            "env_transform": self.env.transform.state_dict(),
            "env_random": self.env.base_env.get_random_state(),
            "eval_random": self.eval_env.base_env.get_random_state(),
        }

    def config_dict(self) -> dict:
        """The run's config as plain values (choices as strings)."""
        return OmegaConf.to_container(OmegaConf.structured(self.cfg), enum_to_str=True)

    def config_yaml(self) -> str:
        """``config.yaml``: the config, then what it realised (``realised``: the variant and
        form as computed, e.g. the as-run division, and the labels the run is filed under)."""
        record = {**self.config_dict(), "realised": self.spec.to_dict()}
        if self.overrides is not None:
            record["overrides"] = self.overrides
        return OmegaConf.to_yaml(OmegaConf.create(record))

    def save_checkpoint(self) -> None:
        """Write ``checkpoints/last.pt`` atomically (a crash keeps the previous one)."""
        atomic_torch_save(self._state(), self.ckpt_path)

    def _restore(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optimizer"])
        self.env.transform.load_state_dict(state["env_transform"])
        self.env.base_env.set_random_state(state["env_random"])
        self.eval_env.base_env.set_random_state(state["eval_random"])
        torch.set_rng_state(state["torch_rng"])
        self.metrics = MetricsTable(state["metrics"])
        self.cycle, self.frames, self.wall_time = (
            state["cycle"],
            state["frames"],
            state["wall_time"],
        )
        self.attempts = list(state.get("attempts", []))  # none in records made before them
        self.warnings = list(state.get("warnings", []))

    def _make_logger(self, state):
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
            _rewrite_csv_scalars(logger)
        return logger

    def _log_row(self, row: dict) -> None:
        if self.logger is None:
            return
        for key, value in row.items():
            if key != "cycle" and isinstance(value, (int, float)) and math.isfinite(value):
                self.logger.log_scalar(key, value, step=row["frames"])

    def _finish(self) -> dict:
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

    # ---- checks -------------------------------------------------------------------------
    def _nonfinite_message(self, what: str) -> str:
        where = self.ckpt_path if self.ckpt_path.exists() else "none yet"
        return f"cycle {self.cycle}: non-finite {what}; stopping (last good checkpoint: {where})"

    def _check_finite_rollout(self, rollout: TensorDictBase) -> None:
        for key, value in rollout.items(True, True):
            if value.is_floating_point() and not torch.isfinite(value).all():
                raise NonFiniteError(self._nonfinite_message(f"rollout entry {key!r}"))


def _rewrite_csv_scalars(logger) -> None:
    """After a resume, TorchRL's CSV files (append-only) may hold rows logged after the
    checkpoint, by the attempt that was killed: rewrite each from the logger's restored
    rows, so that every step appears once."""
    experiment = logger.experiment
    for name, rows in experiment.scalars.items():
        path = pathlib.Path(experiment.log_dir) / "scalars" / f"{name}.csv"
        atomic_write_text(path, "".join(f"{step},{value}\n" for step, value in rows))


def _fmt(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.2f}"


def _progress(cfg, start: int):
    from tqdm.auto import tqdm

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tqdm(
            total=cfg.cycles,
            initial=start,
            disable=not cfg.progress,
            desc=f"{cfg.variant.name}/{cfg.env.name}/s{cfg.seed}",
            unit="cycle",
        )


__all__ = ["NonFiniteError", "PPOTrainer", "is_complete", "library_versions"]
