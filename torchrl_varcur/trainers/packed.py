"""A pack of K seeds trained in one process (spec section 12): ``seeds=K``.

K independent runs share one process and pay its per-call overheads once:

* one batched env of ``[K, N]`` copies, row ``k`` seeded as seed ``s_k``'s single run seeds
  its env, with a normaliser and a reward scaler per row;
* each seed's actor, critic, variance network and loss built exactly as its single run
  builds them (same initial weights, same value estimator, noise generator and running
  statistics) and kept as its own tensors;
* the policy (batched matrix products) and the loss (``torch.vmap``) run for all seeds at
  once on their parameters stacked on a leading seed axis
  (:func:`~torchrl_varcur.modules.stacked.stack_parameters`); each seed's loss is its own
  mean over its own minibatch and the sum over seeds is differentiated, so each seed's
  gradient is its own. Adam (one fused step, tensor by tensor) and gradient-norm clipping
  (``clip_grad_norm_`` per seed and network, as the single run) keep the seeds apart; so do
  the per-seed minibatch shuffles and advantage z-scoring (each seed's value estimator runs
  on its own rollout).

Each seed draws its actions and shuffles from its own random stream
(:class:`~torchrl_varcur.modules.stacked.SeedStream`), seeded as its single run seeds
torch's: no number of one seed depends on another's data or on the pack it is in, and a
packed seed follows its single run up to the float rounding of the batched arithmetic
(tested over whole cycles). Shared: the process, the wall clock (each seed's ``fps`` and
``time_*`` columns are the pack's), and a failure of the env itself (a diverged physics
copy raises for the whole pack, as it would for a single run).

Each seed writes the run directory ``<job dir>/seed=<s>/`` a single run would write, its
``checkpoints/last.pt`` included (a single run's format: ``examples/evaluate.py`` reads it).
The pack's own checkpoint, ``<job dir>/checkpoints/pack.pt``, is written first at every
checkpoint, atomically: a resume (``resume=true`` on the job directory) restarts from it, so
a kill between two seeds' files cannot leave the pack at two cycles. A seed whose rollout,
loss or parameters go non-finite stops alone: its directory gets ``error.txt`` and keeps its
last good checkpoint; its parameters return to their last finite values and take no more
steps, it acts with zeros, and the other seeds go on.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase

from torchrl_varcur.envs.transforms import RunningObservationNorm
from torchrl_varcur.modules.stacked import (
    PackPolicy,
    SeedStream,
    stack_parameters,
    vmap_over_seeds,
)
from torchrl_varcur.objectives import realise
from torchrl_varcur.records.files import (
    atomic_torch_save,
    atomic_write_text,
    load_checkpoint,
)
from torchrl_varcur.records.metrics import MetricsTable
from torchrl_varcur.records.run_dir import (
    CHECKPOINT,
    CONFIG,
    PACK_CHECKPOINT,
    PACK_SEED_DIR,
    SUMMARY,
    RunDirState,
    check_run_dir,
    clear_error,
    config_differences,
    has_record,
    is_complete,
    read_record_config,
    read_summary,
    write_error,
)
from torchrl_varcur.trainers.config import ConfigError, validate_config
from torchrl_varcur.trainers.env_factory import (
    POLICY_INPUT,
    RAW_POLICY_INPUT,
    find_transform,
    make_transformed_env,
)
from torchrl_varcur.trainers.ppo import (
    _EVAL_SEED_OFFSET,
    NonFiniteError,
    PPOTrainer,
    _progress,
    build_modules,
    deterministic_rollout,
    env_options,
    evaluation_row,
    library_versions,
    make_collector,
    make_eval_env,
    train_cycle,
)
from torchrl_varcur.trainers.provenance import provenance
from torchrl_varcur.trainers.schema import TrainConfig

log = logging.getLogger(__name__)


def seed_run_dir(job_dir, seed: int) -> pathlib.Path:
    """Where seed ``seed`` of a pack in ``job_dir`` keeps its run: ``<job_dir>/seed=<seed>``."""
    return pathlib.Path(job_dir) / PACK_SEED_DIR.format(seed)


def pack_seeds(cfg: TrainConfig) -> list[int]:
    """The seeds of a pack: ``seed, seed + 1, ..., seed + seeds - 1``."""
    return [cfg.seed + k for k in range(cfg.seeds)]


class PackMember(PPOTrainer):
    """One seed of a pack: its config, modules, metrics, logger and run directory.

    It writes what a single run writes (``config.yaml``, ``metrics.csv``, ``summary.json``,
    ``checkpoints/last.pt`` in a single run's format, logs, learning curve) with the
    single run's code; the envs, the optimizer and the training loop are the pack's.
    """

    def __init__(self, pack: PackedPPOTrainer, index: int, cfg: TrainConfig, run_state):
        # No envs of its own: PPOTrainer's construction is the pack's (build_modules).
        self.pack, self.index = pack, index
        self.cfg = cfg
        self.spec = pack.spec
        self.run_dir = seed_run_dir(pack.job_dir, cfg.seed)
        self.ckpt_path = self.run_dir / CHECKPOINT
        self.summary_path = self.run_dir / "summary.json"
        self.overrides = pack.overrides
        self.run_state = run_state
        self.frames_per_cycle = cfg.ppo.frames_per_cycle
        self.env, self.eval_env = pack.env, pack.eval_env  # the task's flags (eval_keys)
        self.rnd_loss = None
        torch.manual_seed(cfg.seed)  # the single run's initial weights
        self.actor, self.critic, self.loss = build_modules(
            cfg, self.spec, pack.in_features, pack.env.action_spec[0]
        )
        self.optim = None  # the pack's, over every seed's tensors
        self.clip_groups = [list(m.parameters()) for m in self.networks]
        self.metrics = MetricsTable()
        self.cycle, self.frames, self.wall_time = 0, 0, 0.0
        self.logger = None
        self.attempts: list[dict] = []
        self.warnings: list[str] = []
        self.stopped: str | None = None  # the error that stopped this seed
        # Its own random stream (actions, shuffles), seeded as its single run seeds torch's.
        self.stream = SeedStream(cfg.seed)

    def _state(self) -> dict:
        state = super()._state()
        state["torch_rng"] = self.stream.state  # this seed's stream is its run's stream
        # Own copies: the env-transform rows are views, which would save every seed's.
        return torch.utils._pytree.tree_map(
            lambda x: x.clone() if isinstance(x, torch.Tensor) else x, state
        )

    def config_yaml(self) -> str:
        """The single run's ``config.yaml`` plus ``pack``: the pack's seeds and this one's index."""
        record = OmegaConf.create(super().config_yaml())
        record.pack = {"seeds": self.pack.seeds, "index": self.index}
        return OmegaConf.to_yaml(record)

    def _env_and_optimizer_state(self) -> dict:
        return self.pack.member_state(self.index)


class PackedPPOTrainer:
    """``cfg.seeds = K >= 2`` seeds of one config trained as one pack, each with its own run
    directory under ``job_dir`` (module docstring; spec section 12).

    Args:
        cfg: the composed config, as for :class:`PPOTrainer` (``seed`` is the pack's first).
        job_dir: the job's directory; seed ``s`` runs in ``job_dir/seed=<s>``.
        overrides: the job's command-line overrides, kept in every seed's ``config.yaml``.

    Before any env is built, the config is validated and every seed's directory checked as
    a single run's is (:func:`~torchrl_varcur.records.run_dir.check_run_dir`), and a resume
    needs the pack's checkpoint.
    """

    def __init__(self, cfg: DictConfig | TrainConfig, job_dir, overrides=None):
        self.cfg = cfg = validate_config(cfg)
        if cfg.seeds < 2:
            raise ConfigError(f"a pack has seeds >= 2 (got {cfg.seeds}); seeds=1 is PPOTrainer")
        self.spec = realise(cfg.variant, cfg.form)
        self.job_dir = pathlib.Path(job_dir)
        self.pack_path = self.job_dir / PACK_CHECKPOINT
        self.overrides = list(overrides) if overrides is not None else None
        self.seeds = pack_seeds(cfg)
        seed_cfgs = [dataclasses.replace(cfg, seed=s) for s in self.seeds]
        self.status, self.state, states = self._check_dirs(seed_cfgs)
        ppo = cfg.ppo
        torch.set_num_threads(cfg.torch_threads)
        options = env_options(cfg, ppo.reward_scaling)
        self.env = make_transformed_env(
            cfg.env.name.value, cfg.num_envs, None, pack=self.seeds, **options
        )
        self.eval_env = make_eval_env(
            cfg, cfg.eval_episodes, None, pack=[s + _EVAL_SEED_OFFSET for s in self.seeds]
        )
        # The shapes of one seed's env-transform state, as a single run's checkpoint has it.
        template = make_transformed_env(cfg.env.name.value, 1, 0, **{**options, "num_threads": 1})
        self._single_shapes = {k: v.shape for k, v in template.transform.state_dict().items()}
        template.close()
        self.in_features = self.env.observation_spec[POLICY_INPUT].shape[-1]
        self.members = [
            PackMember(self, k, seed_cfg, state)
            for k, (seed_cfg, state) in enumerate(zip(seed_cfgs, states, strict=True))
        ]
        losses = [m.loss for m in self.members]
        _check_shared_buffers(losses)
        self.names = [name for name, _ in losses[0].named_parameters()]
        # The policy of every seed at once on the [K, N] env, each sampling from its stream.
        self.policy = PackPolicy([m.actor for m in self.members], [m.stream for m in self.members])
        # One Adam over every seed's own tensors: the fused step treats each tensor alone, so
        # each seed's is its single run's step (state and arithmetic).
        self.optim = torch.optim.Adam(
            [p for loss in losses for p in loss.parameters()],
            lr=ppo.lr,
            eps=ppo.adam_eps,
            fused=True,
        )
        # The loss of every seed at once: TorchRL's loss on one seed's minibatch, its terms
        # reduced to that seed's mean (reduction="none" + mean: the single run's "mean").
        self._losses = losses
        loss0 = losses[0]
        loss0.reduction = "none"
        loss0.analytic_entropy_unchecked = True  # no data-dependent branch under vmap
        # randomness="error": the update draws nothing (the streams are the seeds' own).
        self._loss_step = vmap_over_seeds(loss0, self._one_seed_loss, randomness="error")
        self.cycle, self.wall_time = 0, 0.0
        self._cycle_start = None  # the parameters at the update's start, during it

    # ---- construction ------------------------------------------------------------------
    def config_dict(self) -> dict:
        """The pack's config as plain values (``seed`` is its first seed)."""
        return OmegaConf.to_container(OmegaConf.structured(self.cfg), enum_to_str=True)

    def _check_dirs(self, seed_cfgs):
        """Each seed's directory as a single run's, then the pack's checkpoint (the resume state)."""
        cfg = self.cfg
        resume = bool(cfg.resume)
        if has_record(self.job_dir):
            raise ConfigError(
                f"{self.job_dir} holds a single run ({CONFIG}, {SUMMARY} or {CHECKPOINT}), "
                "not a pack: a pack cannot use it; resume it with seeds=1, or choose another "
                "directory"
            )
        states = []
        for seed_cfg in seed_cfgs:
            config = OmegaConf.to_container(OmegaConf.structured(seed_cfg), enum_to_str=True)
            run_dir = seed_run_dir(self.job_dir, seed_cfg.seed)
            # A seed with no record yet (a pack killed while writing its seeds' configs) is
            # fresh, whatever the attempt's resume.
            state = check_run_dir(run_dir, config, resume and has_record(run_dir))
            states.append(RunDirState(state.status))  # the pack's checkpoint is the state
        if not self.pack_path.is_file():
            if resume and not any(has_record(seed_run_dir(self.job_dir, s)) for s in self.seeds):
                raise ConfigError(
                    f"resume=true, but {self.job_dir} holds no pack ({PACK_CHECKPOINT}, the "
                    "seeds' records): nothing to resume; check the path, or drop resume"
                )
            if any(s.status != "fresh" for s in states):
                raise ConfigError(
                    f"{self.job_dir} holds seeds' checkpoints but no pack checkpoint "
                    f"({PACK_CHECKPOINT}): the pack cannot be resumed exactly; start it elsewhere"
                )
            return "fresh", None, states
        if not resume:
            raise ConfigError(
                f"{self.job_dir} already holds a pack ({PACK_CHECKPOINT}): pass resume=true to "
                "continue it, or choose another directory"
            )
        try:
            state = load_checkpoint(self.pack_path)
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
            for s, saved in zip(self.seeds, state["members"], strict=True)
        )
        if int(state["cycle"]) >= int(cfg.cycles) and finished:
            return "complete", state, states
        # (A pack killed after its last checkpoint, before every seed's summary, resumes at
        # its end: the seeds' checkpoints and summaries are written then.)
        return "resume", state, states

    @property
    def run_state(self) -> RunDirState:
        """What this attempt found: ``fresh``, ``resume`` or ``complete`` (the pack's)."""
        return RunDirState(self.status, self.state)

    # ---- the loop -----------------------------------------------------------------------
    @property
    def stopped_seeds(self) -> dict[int, str]:
        """The seeds that stopped (seed -> why), in this attempt or one before it."""
        if self.status == "complete" and self.state is not None:
            saved = [m["stopped"] for m in self.state["members"]]
        else:
            saved = [m.stopped for m in self.members]
        return {s: why for s, why in zip(self.seeds, saved, strict=True) if why is not None}

    @property
    def live(self) -> list[PackMember]:
        """The seeds still training."""
        return [m for m in self.members if m.stopped is None]

    def fit(self) -> list[dict]:
        """Train every seed ``cfg.cycles`` cycles (from the pack's checkpoint when resuming);
        returns the summaries of the seeds that finished."""
        if self.status == "complete":
            log.info("%s: the pack is complete, nothing to train", self.job_dir)
            summaries = [read_summary(m.run_dir) for m in self.members]
            return [summary for summary in summaries if summary is not None]
        try:
            return self._fit()
        except BaseException as err:  # the pack failed: every training seed records why
            for member in self.live:
                write_error(member.run_dir, err)
            raise

    def _fit(self) -> list[dict]:
        cfg, state = self.cfg, self.state
        frames = len(self.seeds) * cfg.ppo.frames_per_cycle
        collector = make_collector(cfg, self.env, self.policy, frames)
        if state is not None:
            self._restore(state)
            log.info("resumed the pack %s at cycle %d", self.job_dir, self.cycle)
        for member in self.live:
            if state is not None:  # the run's identity (its job's overrides) is the record's
                record = read_record_config(member.run_dir) or {}
                member.overrides = record.get("overrides", member.overrides)
            atomic_write_text(member.run_dir / "config.yaml", member.config_yaml())
            member.attempts.append(provenance(member.cfg, self.cycle))
            clear_error(member.run_dir)  # a previous attempt's failure, not this one's
            member.logger = member._make_logger(state and state["members"][member.index])
        progress = _progress(cfg, self.cycle)
        started = time.perf_counter() - self.wall_time
        batches = iter(collector)
        try:
            while self.cycle < cfg.cycles:
                rollout, losses, timings = train_cycle(self, batches)
                self.wall_time = time.perf_counter() - started
                self.cycle += 1
                final = self.cycle == cfg.cycles
                evaluation = None
                if final or self.cycle % cfg.eval_every == 0:
                    evaluation = self.evaluate()
                for member in self.live:
                    k = member.index
                    member.frames += rollout[k].numel()
                    member.wall_time = self.wall_time
                    row = member._cycle_row(rollout[k], losses[k], timings=timings)
                    member.cycle = self.cycle
                    if evaluation is not None:
                        row.update(evaluation[k])
                    member.metrics.append(row)
                    member.metrics.write(member.run_dir / "metrics.csv")
                    member._log_row(row)
                if not self.live:
                    break
                if final or self.cycle % cfg.checkpoint_every == 0:
                    self.save_checkpoint()
                progress.update(1)
        finally:
            progress.close()
            collector.shutdown()
        if not self.live:
            raise NonFiniteError(f"every seed of the pack in {self.job_dir} stopped")
        if state is not None and state["cycle"] >= cfg.cycles:
            self.save_checkpoint()  # resumed at the end: the seeds' files may predate it
        return [member._finish() for member in self.live]

    def _check_finite_rollout(self, rollout: TensorDictBase) -> None:
        """Stop each seed whose rollout holds a non-finite entry."""
        for member in self.live:
            try:
                member._check_finite_rollout(rollout[member.index])
            except NonFiniteError as err:
                self.stop(member, err)

    def update_normaliser(self, rollout: TensorDictBase) -> None:
        """Merge each seed's raw policy inputs into its own normaliser (for the next cycle)."""
        norm = find_transform(self.env, RunningObservationNorm)
        if norm is not None and not norm.update_every_step:
            norm.update(rollout.get(RAW_POLICY_INPUT))

    def estimate(self, rollout: TensorDictBase) -> TensorDictBase:
        """Each seed's value estimator (GAE and the variance signal, the single run's own) on
        its own ``[N, T]`` rollout; returns the rollouts stacked again, ``[K, N, T]``."""
        parts = []
        for member in self.members:
            part = rollout[member.index]
            member.loss.value_estimator(part)
            parts.append(part)
        return torch.stack(parts)

    def _one_seed_loss(self, batch: TensorDictBase) -> TensorDictBase:
        out = self.members[0].loss(batch)
        return out.named_apply(lambda name, v: v.mean() if name.startswith("loss_") else v)

    def optimise(self, rollout: TensorDictBase) -> list[dict[str, float]]:
        """``epochs`` passes of each seed's own shuffled minibatches through all seeds' losses
        at once; per seed, the mean of each term."""
        ppo = self.cfg.ppo
        num_seeds = len(self.seeds)
        loss0 = self.members[0].loss
        data = rollout.reshape(num_seeds, -1).select(*loss0.in_keys, strict=False)
        n = data.shape[1]
        # Each seed's parameters at the update's start: its last finite values.
        self._cycle_start = [
            [p.detach().clone() for p in m.loss.parameters()] for m in self.members
        ]
        history = []
        rows = torch.arange(num_seeds)[:, None]
        for _ in range(ppo.epochs):
            # Each seed its own permutation, from its own stream: one gather per epoch.
            order = torch.stack(
                [torch.randperm(n, generator=m.stream.generator) for m in self.members]
            )
            shuffled = data[rows, order]
            for batch in shuffled.split(ppo.minibatch_size, dim=1):
                params = stack_parameters(self._losses, self.names)
                terms = self._loss_step(params, batch)
                loss_keys = [k for k in terms.keys() if k.startswith("loss_")]
                total = sum(terms.get(k) for k in loss_keys)
                finite = torch.isfinite(total)
                if not finite.all():
                    self._stop_nonfinite_losses(terms, loss_keys, finite)
                self.optim.zero_grad(set_to_none=True)
                total.sum().backward()  # rows do not mix: each seed's gradient is its own
                for member in self.members:
                    if member.stopped is not None:  # Adam leaves a tensor without grad alone
                        for p in member.loss.parameters():
                            p.grad = None
                    elif ppo.max_grad_norm is not None:  # as its single run clips
                        for group in member.clip_groups:
                            torch.nn.utils.clip_grad_norm_(group, ppo.max_grad_norm)
                self.optim.step()
                history.append(terms.detach())
        for member in self.live:
            for name, p in member.loss.named_parameters():
                if not torch.isfinite(p).all():
                    self._restore_cycle_start(member)
                    message = member._nonfinite_message(f"parameter {name!r}")
                    self.stop(member, NonFiniteError(message))
                    break
        self._cycle_start = None
        self.policy.refresh()  # the next rollout's policy: the parameters just updated
        # Each term's mean over the minibatches, per seed (as the single run logs it).
        terms = torch.stack(history)  # [minibatches, K]
        count = len(history)
        means = {
            key: (terms.get(key).double().reshape(count, num_seeds, -1).mean(-1).sum(0) / count)
            for key in terms.keys()
        }
        return [{key: value[k].item() for key, value in means.items()} for k in range(num_seeds)]

    def _stop_nonfinite_losses(self, terms, loss_keys, finite) -> None:
        for member in self.live:
            if not finite[member.index]:
                bad = next(
                    (k for k in loss_keys if not terms.get(k)[member.index].isfinite().all()),
                    "sum of the loss terms",
                )
                message = member._nonfinite_message(f"loss term {bad!r}")
                self.stop(member, NonFiniteError(message))

    def stop(self, member: PackMember, err: NonFiniteError) -> None:
        """Stop one seed: ``error.txt`` in its directory (its last good checkpoint stays); its
        parameters go back to their last finite values and take no more steps, and it acts
        with zeros; the other seeds go on."""
        if member.stopped is not None:
            return
        log.warning("seed %d stopped: %s", member.cfg.seed, err)
        member.stopped = str(err)
        write_error(member.run_dir, err)
        member.record_stop(err)
        if self._cycle_start is not None:
            self._restore_cycle_start(member)
        self.policy.frozen[member.index] = True

    @torch.no_grad()
    def _restore_cycle_start(self, member: PackMember) -> None:
        saved = self._cycle_start[member.index]
        for p, value in zip(member.loss.parameters(), saved, strict=True):
            p.copy_(value)

    def evaluate(self) -> list[dict[str, float]]:
        """Every seed's deterministic policy on its own ``eval_episodes`` fresh episodes."""
        td = deterministic_rollout(self.eval_env, self.env, self.policy, self.cfg.ppo.eval_action)
        return [evaluation_row(td[k]) for k in range(len(self.seeds))]

    # ---- checkpoints ----------------------------------------------------------------------
    def member_state(self, k: int) -> dict:
        """Seed ``k``'s optimizer, env-transform and env random states in a single run's format."""
        optim = self.optim.state_dict()
        size = len(self.names)  # seed k's tensors are the optimizer's k*size .. k*size+size-1
        state = {
            i: optim["state"][k * size + i] for i in range(size) if k * size + i in optim["state"]
        }
        groups = [{**group, "params": list(range(size))} for group in optim["param_groups"]]
        transform = {}
        for key, value in self.env.transform.state_dict().items():
            single = self._single_shapes[key]
            if value.shape == single:  # not per seed (clip bounds, ...)
                transform[key] = value
            else:  # per seed: row k, in a single run's shape (the running returns: [N, 1])
                row = value[k]
                transform[key] = row.reshape(single) if row.numel() == single.numel() else row
        n, e = self.cfg.num_envs, self.cfg.eval_episodes
        env_random = self.env.base_env.get_random_state()
        eval_random = self.eval_env.base_env.get_random_state()
        return {
            "optimizer": {"state": state, "param_groups": groups},
            "env_transform": transform,
            "env_random": env_random[k * n : (k + 1) * n],
            "eval_random": eval_random[k * e : (k + 1) * e],
        }

    def _state(self) -> dict:
        return {
            "cycle": self.cycle,
            "wall_time": self.wall_time,
            "members": [
                {
                    "loss": m.loss.state_dict(),
                    "frames": m.frames,
                    "metrics": m.metrics.rows,
                    "logger": m.logger.state_dict()
                    if m.logger is not None and hasattr(m.logger, "state_dict")
                    else None,
                    "stopped": m.stopped,
                    "stream": m.stream.state,
                    "attempts": m.attempts,
                    "warnings": m.warnings,
                }
                for m in self.members
            ],
            "optimizer": self.optim.state_dict(),
            "env_transform": self.env.transform.state_dict(),
            "env_random": self.env.base_env.get_random_state(),
            "eval_random": self.eval_env.base_env.get_random_state(),
            "torch_rng": torch.get_rng_state(),
            "config": self.config_dict(),
            "seeds": self.seeds,
            "versions": library_versions(),
        }

    def save_checkpoint(self) -> None:
        """The pack's checkpoint (atomically, first), then each training seed's ``last.pt``."""
        atomic_torch_save(self._state(), self.pack_path)
        for member in self.live:
            member.save_checkpoint()

    def _restore(self, state: dict) -> None:
        for member, saved in zip(self.members, state["members"], strict=True):
            member.loss.load_state_dict(saved["loss"])
            member.metrics = MetricsTable(saved["metrics"])
            member.frames = saved["frames"]
            member.cycle, member.wall_time = state["cycle"], state["wall_time"]
            member.stopped = saved["stopped"]
            member.attempts = list(saved.get("attempts", []))
            member.warnings = list(saved.get("warnings", []))
            member.stream.state = saved["stream"]
            if member.stopped is not None:
                self.policy.frozen[member.index] = True
        self.optim.load_state_dict(state["optimizer"])
        self.env.transform.load_state_dict(state["env_transform"])
        self.env.base_env.set_random_state(state["env_random"])
        self.eval_env.base_env.set_random_state(state["eval_random"])
        torch.set_rng_state(state["torch_rng"])
        self.cycle, self.wall_time = state["cycle"], state["wall_time"]
        self.policy.refresh()


def _check_shared_buffers(losses) -> None:
    """The vmapped update swaps in each seed's parameters only: every buffer its forward
    reads (coefficients, clip bounds) must be the same for all seeds. Per-seed state lives in
    the value estimators (running statistics, the noise generator), which run per seed."""
    first = {
        k: v for k, v in losses[0].state_dict().items() if not k.startswith("_value_estimator.")
    }
    names = {n for n, _ in losses[0].named_parameters()}
    for loss in losses[1:]:
        state = loss.state_dict()
        for key, value in first.items():
            if key not in names and isinstance(value, torch.Tensor):
                if not torch.equal(state[key], value):
                    raise ValueError(f"the seeds' losses differ in buffer {key!r}: cannot pack")


__all__ = ["PackMember", "PackedPPOTrainer", "pack_seeds", "seed_run_dir"]
