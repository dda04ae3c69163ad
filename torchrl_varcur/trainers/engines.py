"""How a trainer's seeds share the machine: one seed alone, or K seeds packed.

An engine owns what its seeds share (the env, the evaluation env, the policy the collector
calls, the optimizer, the random streams) and runs a cycle's numeric steps for all of them:
check the rollout, update the normaliser, estimate (GAE and the signal), optimise, evaluate;
it also writes and restores what it holds in a checkpoint. The loop itself, the schedule and
each seed's record are the trainer's (:class:`~torchrl_varcur.trainers.trainer.VarianceTrainer`).

* :class:`SingleSeed`: one run as it always ran: its env of ``N`` copies, its actor as the
  policy, torch's global stream for actions and shuffles, one fused Adam.
* :class:`SeedPack` (spec section 12): one ``[K, N]`` env seeded row by row as each single
  run, each seed's modules built as its single run builds them, their parameters then held
  as rows of stacked leaves (:class:`~torchrl_varcur.modules.stacked.StackedParameters`: one
  fused Adam over the leaves, each seed's row its own state), the policy and the update as
  batched matrix products on the stacked weights (the update's
  reductions per seed: :class:`~torchrl_varcur.objectives.packed.PackedVarianceLoss`, tested
  against TorchRL's loss; or that loss under ``torch.vmap`` where the batched one does not
  cover the loss), a random stream per seed (:class:`~torchrl_varcur.modules.stacked.SeedStream`).
  No number of one seed depends on another's data or on its place in the pack; a packed seed
  follows its single run up to the batched arithmetic's rounding.
"""

from __future__ import annotations

import dataclasses
import logging

import torch
from tensordict import TensorDictBase

from torchrl_varcur.envs.transforms import RunningObservationNorm
from torchrl_varcur.errors import NonFiniteError
from torchrl_varcur.modules.stacked import (
    PackPolicy,
    SeedStream,
    StackedParameters,
    vmap_over_seeds,
)
from torchrl_varcur.objectives.packed import PackedVarianceLoss, packed_loss_unsupported
from torchrl_varcur.objectives.variants import Signal
from torchrl_varcur.records.files import atomic_torch_save
from torchrl_varcur.records.run_dir import PACK_SEED_DIR, RunDirState, pack_checkpoint
from torchrl_varcur.trainers.components import (
    EVAL_SEED_OFFSET,
    build_modules,
    deterministic_rollout,
    env_options,
    evaluation_row,
    library_versions,
    make_eval_env,
)
from torchrl_varcur.trainers.env_factory import (
    POLICY_INPUT,
    RAW_POLICY_INPUT,
    find_transform,
    make_transformed_env,
)
from torchrl_varcur.trainers.run import SeedRun
from torchrl_varcur.variance.rnd import make_rnd

log = logging.getLogger(__name__)


def seed_run_dir(job_dir, seed: int):
    """Where seed ``seed`` of a pack in ``job_dir`` keeps its run: ``<job_dir>/seed=<seed>``."""
    import pathlib

    return pathlib.Path(job_dir) / PACK_SEED_DIR.format(seed)


def _update_normaliser(env, rollout: TensorDictBase) -> None:
    # Merge the rollout's raw policy inputs into the running normaliser (for the next cycle).
    norm = find_transform(env, RunningObservationNorm)
    if norm is not None and not norm.update_every_step:
        norm.update(rollout.get(RAW_POLICY_INPUT))


def _shared_state(engine) -> dict:
    # What an engine holds for its seeds: the optimizer, the env's transforms (normalisers,
    # reward scalers) and random states, and torch's stream.
    return {
        "optimizer": engine.optim.state_dict(),
        "env_transform": engine.env.transform.state_dict(),
        "env_random": engine.env.base_env.get_random_state(),
        "eval_random": engine.eval_env.base_env.get_random_state(),
        "torch_rng": torch.get_rng_state(),
    }


def _restore_shared(engine, state: dict) -> None:
    engine.optim.load_state_dict(state["optimizer"])
    engine.env.transform.load_state_dict(state["env_transform"])
    engine.env.base_env.set_random_state(state["env_random"])
    engine.eval_env.base_env.set_random_state(state["eval_random"])
    torch.set_rng_state(state["torch_rng"])


class SingleSeed:
    """One seed alone (module docstring): the run a single ``train.py`` job is."""

    packed = False

    def __init__(self, cfg, spec, run_dir, run_state: RunDirState, overrides):
        ppo = cfg.ppo
        torch.manual_seed(cfg.seed)
        self.env = make_transformed_env(
            cfg.env.name.value, cfg.num_envs, cfg.seed, **env_options(cfg, ppo.reward_scaling)
        )
        self.eval_env = make_eval_env(cfg, cfg.eval_episodes, cfg.seed + EVAL_SEED_OFFSET)
        in_features = self.env.observation_spec[POLICY_INPUT].shape[-1]
        rnd_loss = None
        if spec.signal == Signal.rnd:
            # TorchRL's RNDTransform writes ("next", "intrinsic_reward") at every training
            # step (from the raw policy input: it normalises with statistics of its own);
            # its RNDLoss, sharing the networks, trains the predictor (loss_variance_net).
            rnd_transform, rnd_loss = make_rnd(
                RAW_POLICY_INPUT if ppo.obs_norm else POLICY_INPUT,
                in_features,
                num_cells=ppo.num_cells,
                seed=cfg.seed,
            )
            self.env.append_transform(rnd_transform)
        actor, critic, loss = build_modules(
            cfg, spec, in_features, self.env.action_spec, rnd_loss=rnd_loss
        )
        self.run = SeedRun(
            cfg,
            spec,
            run_dir,
            actor,
            critic,
            loss,
            run_state,
            self.env.base_env.tasks[0].flags,
            overrides=overrides,
            rnd_loss=rnd_loss,
        )
        self.runs = [self.run]
        self.cfg = cfg
        self.policy = actor
        self.frames_per_cycle = ppo.frames_per_cycle
        # fused: one kernel per update step instead of a dozen ops per parameter (~10% of a
        # 64-sample minibatch's update); Adam's arithmetic to the last bit or so.
        self.optim = torch.optim.Adam(loss.parameters(), lr=ppo.lr, eps=ppo.adam_eps, fused=True)

    def begin(self, fresh: bool) -> None:
        """Before the collector: sampling draws from torch's global stream; a fresh run seeds
        it here, so that it does not depend on what ran in this process since construction."""
        if fresh:
            torch.manual_seed(self.cfg.seed)

    @staticmethod
    def part(rollout: TensorDictBase, k: int) -> TensorDictBase:
        """Run ``k``'s part of the rollout (alone: all of it)."""
        return rollout

    def fail(self, err: NonFiniteError) -> None:
        """A non-finite rollout, loss or parameter: the run stops (``error.txt``,
        ``summary.json`` saying why; its last good checkpoint stays)."""
        self.run.record_stop(err)

    # ---- a cycle's steps ----------------------------------------------------------------
    def _check_finite_rollout(self, rollout: TensorDictBase) -> None:
        self.run.check_finite_rollout(rollout)  # a single run stops by failing

    def update_normaliser(self, rollout: TensorDictBase) -> None:
        """Merge the rollout's raw policy inputs into the running normaliser (for the next cycle)."""
        _update_normaliser(self.env, rollout)

    def estimate(self, rollout: TensorDictBase) -> TensorDictBase:
        """Once per rollout: the advantage (GAE) and the variance signal ``sigma_hat``, in the
        order the form needs (:class:`~torchrl_varcur.objectives.WithVarianceSignal`),
        written into ``rollout``, which is returned."""
        return self.run.loss.value_estimator(rollout)

    def optimise(self, rollout: TensorDictBase) -> list[dict[str, float]]:
        """``epochs`` passes of shuffled minibatches through the loss; the mean of each term."""
        ppo = self.cfg.ppo
        run, loss = self.run, self.run.loss
        flat = rollout.reshape(-1).select(*loss.in_keys, strict=False)
        sums: dict[str, float] = {}
        count = 0
        for _ in range(ppo.epochs):
            # Shuffle with torch's global generator: checkpointed, so a resumed run repeats it.
            # One gather per epoch; the minibatches are then views of consecutive slices.
            shuffled = flat[torch.randperm(flat.numel())]
            for batch in shuffled.split(ppo.minibatch_size):
                terms = loss(batch)
                loss_terms = {k: v for k, v in terms.items() if k.startswith("loss_")}
                total = sum(loss_terms.values())
                if not torch.isfinite(total).all():  # a non-finite term makes the sum so
                    bad = (
                        f"loss term {k!r}" for k, v in loss_terms.items() if not v.isfinite().all()
                    )
                    raise NonFiniteError(run.nonfinite_message(next(bad, "sum of the loss terms")))
                self.optim.zero_grad(set_to_none=True)
                total.backward()
                if ppo.max_grad_norm is not None:
                    for group in run.clip_groups:
                        torch.nn.utils.clip_grad_norm_(group, ppo.max_grad_norm)
                self.optim.step()
                for key, value in terms.items():
                    sums[key] = sums.get(key, 0.0) + float(value.detach().mean())
                count += 1
        for name, p in loss.named_parameters():
            if not torch.isfinite(p).all():
                raise NonFiniteError(run.nonfinite_message(f"parameter {name!r}"))
        return [{k: v / count for k, v in sums.items()}]

    def evaluate(self) -> list[dict[str, float]]:
        """The deterministic policy on ``eval_episodes`` fresh episodes (:func:`evaluation_row`)."""
        td = deterministic_rollout(self.eval_env, self.env, self.policy, self.cfg.ppo.eval_action)
        return [evaluation_row(td)]

    # ---- checkpoints --------------------------------------------------------------------
    def shared_state(self) -> dict:
        """What the engine holds of the run: optimizer, env transforms and random states."""
        return _shared_state(self)

    def save_checkpoint(self, cycle: int, wall_time: float, config: dict) -> None:
        """The run's ``checkpoints/last.pt`` (its cycle and config are the run's own)."""
        self.run.save_checkpoint(self.shared_state())

    def restore(self, state: dict) -> tuple[int, float]:
        """Restore a single run's checkpoint; returns its cycle and wall time."""
        self.run.restore(state)
        _restore_shared(self, state)
        return state["cycle"], state["wall_time"]


class SeedPack:
    """``K >= 2`` seeds in one process (module docstring)."""

    packed = True
    #: The update as :class:`~torchrl_varcur.objectives.packed.PackedVarianceLoss` (batched
    #: matrix products, every reduction per seed) where the loss allows it; ``False``, or a
    #: loss it does not cover, runs TorchRL's loss under ``torch.vmap`` (``update_path``).
    batched_update = True

    def __init__(self, cfg, spec, job_dir, seeds, states, overrides, job_seeds=None):
        ppo = cfg.ppo
        self.cfg, self.seeds, self.job_dir = cfg, list(seeds), job_dir
        # A part of a pack split over processes holds some of the job's seeds: its own
        # checkpoint; each seed's record names the job's seeds and its place among them.
        job_seeds = self.seeds if job_seeds is None else list(job_seeds)
        self.pack_path = job_dir / pack_checkpoint(self.seeds, job_seeds)
        options = env_options(cfg, ppo.reward_scaling)
        self.env = make_transformed_env(
            cfg.env.name.value, cfg.num_envs, None, pack=self.seeds, **options
        )
        self.eval_env = make_eval_env(
            cfg, cfg.eval_episodes, None, pack=[s + EVAL_SEED_OFFSET for s in self.seeds]
        )
        # The shapes of one seed's env-transform state, as a single run's checkpoint has it.
        template = make_transformed_env(cfg.env.name.value, 1, 0, **{**options, "num_threads": 1})
        self._single_shapes = {k: v.shape for k, v in template.transform.state_dict().items()}
        template.close()
        self.in_features = in_features = self.env.observation_spec[POLICY_INPUT].shape[-1]
        flags = self.env.base_env.tasks[0].flags
        self.runs = []
        self.streams = []
        for k, (seed, state) in enumerate(zip(self.seeds, states, strict=True)):
            seed_cfg = dataclasses.replace(cfg, seed=seed)
            torch.manual_seed(seed)  # the single run's initial weights
            actor, critic, loss = build_modules(
                seed_cfg, spec, in_features, self.env.action_spec[0]
            )
            run = SeedRun(
                seed_cfg,
                spec,
                seed_run_dir(job_dir, seed),
                actor,
                critic,
                loss,
                state,
                flags,
                overrides=overrides,
                pack={"seeds": job_seeds, "index": job_seeds.index(seed)},
            )
            run.index = k
            # Its own random stream (actions, shuffles), seeded as its single run seeds torch's.
            run.stream = SeedStream(seed)
            self.runs.append(run)
        losses = [r.loss for r in self.runs]
        _check_shared_buffers(losses)
        self.names = [name for name, _ in losses[0].named_parameters()]
        # The seeds' parameters as the rows of one leaf per name (each seed's tensors become
        # views of its rows): the update and its optimizer run on the leaves.
        self._stack = StackedParameters(losses, self.names)
        ids = {id(p): i for i, p in enumerate(losses[0].parameters())}
        self._clip_groups = [[ids[id(p)] for p in group] for group in self.runs[0].clip_groups]
        # The policy of every seed at once on the [K, N] env, each sampling from its stream.
        self.policy = PackPolicy([r.actor for r in self.runs], [r.stream for r in self.runs])
        self.frames_per_cycle = len(self.seeds) * ppo.frames_per_cycle
        # One Adam over the leaves: its step is elementwise, so row k is seed k's single-run
        # step (state and arithmetic, to float rounding: a fused step's vector lanes against
        # the single run's scalar tail), and every seed steps on its own gradient.
        self.optim = torch.optim.Adam(self._stack.leaves, lr=ppo.lr, eps=ppo.adam_eps, fused=True)
        # The loss of every seed at once, ``step(stacked parameters, [K, B] minibatch)``.
        self._losses = losses
        reason = packed_loss_unsupported(losses[0]) if self.batched_update else "switched off"
        if reason is None:
            # Batched matrix products on the stacked weights, every reduction per seed.
            self.update_path = "batched"
            self._loss_step = PackedVarianceLoss(losses)
        else:
            # TorchRL's loss on one seed's minibatch under vmap, its terms reduced to that
            # seed's mean (reduction="none" + mean: the single run's "mean").
            log.info("the pack's update runs the loss under torch.vmap: %s", reason)
            self.update_path = "vmap"
            loss0 = losses[0]
            loss0.reduction = "none"
            loss0.analytic_entropy_unchecked = True  # no data-dependent branch under vmap
            # randomness="error": the update draws nothing (the streams are the seeds' own).
            self._loss_step = vmap_over_seeds(loss0, self._one_seed_loss, randomness="error")
        self._cycle_start = None  # the parameters at the update's start, during it
        self._frozen = {}  # a stopped seed's index: its parameters, kept in its rows

    @property
    def live(self) -> list[SeedRun]:
        """The seeds still training."""
        return [r for r in self.runs if r.stopped is None]

    def begin(self, fresh: bool) -> None:
        """Nothing to seed: each seed's stream was seeded with it."""

    @staticmethod
    def part(rollout: TensorDictBase, k: int) -> TensorDictBase:
        """Seed ``k``'s ``[N, T]`` part of the pack's ``[K, N, T]`` rollout."""
        return rollout[k]

    def fail(self, err: NonFiniteError) -> None:
        """Nothing to do: a pack stops its non-finite seeds one by one (:meth:`stop`) and
        never raises for one of them."""

    # ---- a cycle's steps ----------------------------------------------------------------
    def _check_finite_rollout(self, rollout: TensorDictBase) -> None:
        """Stop each seed whose rollout holds a non-finite entry."""
        for run in self.live:
            try:
                run.check_finite_rollout(rollout[run.index])
            except NonFiniteError as err:
                self.stop(run, err)

    def update_normaliser(self, rollout: TensorDictBase) -> None:
        """Merge each seed's raw policy inputs into its own normaliser (for the next cycle)."""
        _update_normaliser(self.env, rollout)

    def estimate(self, rollout: TensorDictBase) -> TensorDictBase:
        """Each seed's value estimator (GAE and the variance signal, the single run's own) on
        its own ``[N, T]`` rollout; returns the rollouts stacked again, ``[K, N, T]``."""
        parts = []
        for run in self.runs:
            part = rollout[run.index]
            run.loss.value_estimator(part)
            parts.append(part)
        return torch.stack(parts)

    def _one_seed_loss(self, batch: TensorDictBase) -> TensorDictBase:
        out = self.runs[0].loss(batch)
        return out.named_apply(lambda name, v: v.mean() if name.startswith("loss_") else v)

    def optimise(self, rollout: TensorDictBase) -> list[dict[str, float]]:
        """``epochs`` passes of each seed's own shuffled minibatches through all seeds' losses
        at once; per seed, the mean of each term."""
        ppo = self.cfg.ppo
        num_seeds = len(self.seeds)
        loss0 = self.runs[0].loss
        data = rollout.reshape(num_seeds, -1).select(*loss0.in_keys, strict=False)
        n = data.shape[1]
        # Each seed's parameters at the update's start: its last finite values.
        self._cycle_start = [[p.detach().clone() for p in r.loss.parameters()] for r in self.runs]
        history = []
        rows = torch.arange(num_seeds)[:, None]
        for _ in range(ppo.epochs):
            # Each seed its own permutation, from its own stream: one gather per epoch.
            order = torch.stack(
                [torch.randperm(n, generator=r.stream.generator) for r in self.runs]
            )
            shuffled = data[rows, order]
            for batch in shuffled.split(ppo.minibatch_size, dim=1):
                params = self._stack()
                terms = self._loss_step(params, batch)
                loss_keys = [k for k in terms.keys() if k.startswith("loss_")]
                total = sum(terms.get(k) for k in loss_keys)
                finite = torch.isfinite(total)
                if not finite.all():
                    self._stop_nonfinite_losses(terms, loss_keys, finite)
                self.optim.zero_grad(set_to_none=True)
                total.sum().backward()  # rows do not mix: each seed's gradient is its own
                stopped = [r.index for r in self.runs if r.stopped is not None]
                if stopped:  # no NaN into their moments (their rows are kept: _freeze)
                    for leaf in self._stack.leaves:
                        if leaf.grad is not None:
                            leaf.grad[stopped] = 0.0
                if ppo.max_grad_norm is not None:  # per seed and network, as its single run
                    self._stack.clip_grad_norm_(self._clip_groups, ppo.max_grad_norm)
                self.optim.step()
                self._write_frozen()
                history.append(terms.detach())
        for run in self.live:
            names = (n for n, p in run.loss.named_parameters() if not torch.isfinite(p).all())
            name = next(names, None)
            if name is not None:
                self.stop(run, NonFiniteError(run.nonfinite_message(f"parameter {name!r}")))
        self._write_frozen()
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
        for run in self.live:
            if not finite[run.index]:
                bad = next(
                    (k for k in loss_keys if not terms.get(k)[run.index].isfinite().all()),
                    "sum of the loss terms",
                )
                self.stop(run, NonFiniteError(run.nonfinite_message(f"loss term {bad!r}")))

    def stop(self, run: SeedRun, err: NonFiniteError) -> None:
        """Stop one seed: ``error.txt`` and a ``summary.json`` saying why (its last good
        checkpoint stays); its parameters go back to their last finite values and take no
        more steps, and it acts with zeros; the other seeds go on."""
        if run.stopped is not None:
            return
        log.warning("seed %d stopped: %s", run.cfg.seed, err)
        run.record_stop(err)
        self._freeze(run, self._cycle_start[run.index] if self._cycle_start is not None else None)
        self.policy.frozen[run.index] = True

    @torch.no_grad()
    def _freeze(self, run: SeedRun, values=None) -> None:
        # A stopped seed keeps ``values`` (its parameters at the update's start during an
        # update, else its parameters now): written into its rows of the leaves after each
        # optimizer step (not at once: a forward's saved tensors may view them), whatever the
        # optimizer's step did there. Its moments go to zero, and its gradients are zeroed
        # in each minibatch, so that the pack's optimizer state holds no NaN for it.
        if values is None:
            values = [p.detach() for p in run.loss.parameters()]
        self._frozen[run.index] = [v.clone() for v in values]
        for leaf in self._stack.leaves:
            for key, value in self.optim.state.get(leaf, {}).items():
                if key != "step":
                    value[run.index] = 0.0

    @torch.no_grad()
    def _write_frozen(self) -> None:
        for k, values in self._frozen.items():
            for i, (leaf, value) in enumerate(zip(self._stack.leaves, values, strict=True)):
                self._stack.row(i, leaf, k).copy_(value)

    def evaluate(self) -> list[dict[str, float]]:
        """Every seed's deterministic policy on its own ``eval_episodes`` fresh episodes."""
        td = deterministic_rollout(self.eval_env, self.env, self.policy, self.cfg.ppo.eval_action)
        return [evaluation_row(td[k]) for k in range(len(self.seeds))]

    # ---- checkpoints ----------------------------------------------------------------------
    def member_state(self, k: int) -> dict:
        """Seed ``k``'s optimizer, env-transform and random states in a single run's format."""
        optim = self.optim.state_dict()
        # The optimizer's tensors are the leaves (one per name, in a single run's order): seed
        # k's state is row k of each moment, and the step count they share.
        state = {
            i: {
                key: value if key == "step" else self._stack.row(i, value, k)
                for key, value in saved.items()
            }
            for i, saved in optim["state"].items()
        }
        groups = [
            {**group, "params": list(range(len(self.names)))} for group in optim["param_groups"]
        ]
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
            "torch_rng": self.runs[k].stream.state,  # this seed's stream is its run's stream
        }

    def pack_state(self, cycle: int, wall_time: float, config: dict) -> dict:
        """The pack's own checkpoint: every seed's own state and stream, and what the seeds
        share (the optimizer, the env, torch's stream)."""
        return {
            "cycle": cycle,
            "wall_time": wall_time,
            "members": [{**r.own_state(), "stream": r.stream.state} for r in self.runs],
            **_shared_state(self),
            "config": config,
            "seeds": self.seeds,
            "versions": library_versions(),
        }

    def save_checkpoint(self, cycle: int, wall_time: float, config: dict) -> None:
        """The pack's checkpoint (atomically, first), then each training seed's ``last.pt``
        in a single run's format (its own tensors: views would save every seed's)."""
        atomic_torch_save(self.pack_state(cycle, wall_time, config), self.pack_path)
        for run in self.live:
            state = run.state(self.member_state(run.index))
            state = torch.utils._pytree.tree_map(
                lambda x: x.clone() if isinstance(x, torch.Tensor) else x, state
            )
            atomic_torch_save(state, run.ckpt_path)

    def restore(self, state: dict) -> tuple[int, float]:
        """Restore the pack's checkpoint; returns its cycle and wall time."""
        for run, saved in zip(self.runs, state["members"], strict=True):
            run.restore(saved)
            run.stream.state = saved["stream"]
            if run.stopped is not None:
                self.policy.frozen[run.index] = True
        _restore_shared(self, {**state, "optimizer": self._stacked_optimizer(state["optimizer"])})
        for run in self.runs:
            if run.stopped is not None:
                self._freeze(run)
        self.policy.refresh()
        return state["cycle"], state["wall_time"]

    def _stacked_optimizer(self, saved: dict) -> dict:
        """``saved`` (a pack checkpoint's optimizer state) for the leaves. Before the leaves,
        a pack's Adam held each seed's tensors (seed k's tensor i at ``k * n + i``): those
        states become rows, the step count the seeds' largest (the training seeds')."""
        n, num_seeds = len(self.names), len(self.seeds)
        (group,) = saved["param_groups"]
        if len(group["params"]) == n:
            for i, entry in saved["state"].items():
                for key, value in entry.items():
                    if key != "step" and value.shape != self._stack.leaves[i].shape:
                        raise ValueError(
                            f"the pack checkpoint's Adam state {key!r} of tensor {i} has shape "
                            f"{tuple(value.shape)}, its leaf {tuple(self._stack.leaves[i].shape)}"
                        )
            return saved
        if len(group["params"]) != n * num_seeds:
            raise ValueError(
                f"the pack checkpoint's optimizer holds {len(group['params'])} tensors: "
                f"neither {n} (stacked) nor {n} per seed for {num_seeds} seeds"
            )
        state = {}
        for i in range(n):
            rows = [saved["state"].get(k * n + i) for k in range(num_seeds)]
            if all(row is None for row in rows):
                continue
            like = next(row for row in rows if row is not None)
            steps = [row["step"] for row in rows if row is not None]
            entry = {"step": max(steps, key=float).clone()}
            for key, value in like.items():
                if key != "step":
                    leaf = torch.zeros_like(self._stack.leaves[i], dtype=value.dtype)
                    for k, row in enumerate(rows):
                        if row is not None:
                            self._stack.row(i, leaf, k).copy_(row[key])
                    entry[key] = leaf
            state[i] = entry
        return {"state": state, "param_groups": [{**group, "params": list(range(n))}]}


def _check_shared_buffers(losses) -> None:
    """The pack's update (batched or vmapped) swaps in each seed's parameters only: every
    buffer its forward reads (coefficients, clip bounds) must be the same for all seeds.
    Per-seed state lives in the value estimators (running statistics, the noise generator),
    which run per seed."""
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


__all__ = ["SeedPack", "SingleSeed", "seed_run_dir"]
