"""The pieces a trainer is built from, whatever its number of seeds: the env's options, the
evaluation env, the modules (policy, critic, ``ClipPPOVarianceLoss``), TorchRL's collector,
one cycle's steps, the evaluation rollout and its row, the libraries' versions."""

from __future__ import annotations

import logging
import math
import pathlib
import time
import warnings

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.objectives import ValueEstimators

from torchrl_varcur.envs.suite import EPISODE_STEPS
from torchrl_varcur.envs.transforms import RunningObservationNorm
from torchrl_varcur.modules import make_actor, make_critic
from torchrl_varcur.objectives import ClipPPOVarianceLoss
from torchrl_varcur.records.files import atomic_write_text
from torchrl_varcur.trainers.env_factory import (
    EPISODE_REWARD,
    POLICY_INPUT,
    find_transform,
    make_transformed_env,
)
from torchrl_varcur.trainers.outcomes import episode_outcomes
from torchrl_varcur.trainers.schema import TrainConfig

log = logging.getLogger(__name__)

#: The evaluation env draws its episodes from a stream of its own, apart from training's.
EVAL_SEED_OFFSET = 1_000_003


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


def rewrite_csv_scalars(logger) -> None:
    """After a resume, TorchRL's CSV files (append-only) may hold rows logged after the
    checkpoint, by the attempt that was killed: rewrite each from the logger's restored
    rows, so that every step appears once."""
    experiment = logger.experiment
    for name, rows in experiment.scalars.items():
        path = pathlib.Path(experiment.log_dir) / "scalars" / f"{name}.csv"
        atomic_write_text(path, "".join(f"{step},{value}\n" for step, value in rows))


def fmt_rate(x: float) -> str:
    """``x`` with two decimals, ``-`` for NaN (the progress bar's success)."""
    return "-" if math.isnan(x) else f"{x:.2f}"


def progress_bar(cfg, start: int):
    """tqdm's bar over ``cfg.cycles`` from ``start`` (disabled with ``progress=false``)."""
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
