"""A batched TorchRL env over many copies of one Panda scene (``batch_size=[num_envs]``).

The copies share one compiled ``MjModel`` (``Physics.copy(share_model=True)``) and run
the dm_control task code of :mod:`torchrl_varcur.envs.tasks`: the same reset, the same
vectorised IK controller, the same ``Physics.step`` and the same observation and reward
methods as the dm_control env, so that for the same per-copy seed both give the same
trajectories. Python work per step is a handful of numpy calls over all copies; the
physics (``mj_step``) dominates from 16 copies on.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_varcur.envs.suite import EPISODE_STEPS, N_SUB_STEPS, make_physics, make_task
from torchrl_varcur.envs.tasks import (
    check_action,
    contact_sensor_address,
    step_holding_contacts,
)

_OBS_KEYS = ("observation", "achieved_goal", "desired_goal")


def copy_seeds(seed: int | None, num_envs: int) -> list[int]:
    """Per-copy integer seeds derived from one seed (``numpy.random.SeedSequence``)."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(num_envs)]


class PandaBatchEnv(EnvBase):
    """``num_envs`` copies of a Panda task, stepped in one process.

    Args:
        name: suite name (``PandaReachDense``, ``PandaReach``, ``PandaPushDense``, ``PandaPush``,
            ``PandaReachDecoyDense``, ``PandaReachDecoy``).

    Keyword Args:
        num_envs: number of copies (>= 1).
        seed: seeds copy ``i`` with ``copy_seeds(seed, num_envs)[i]``; ``None`` draws fresh entropy.
        device: device of the output tensors (simulation runs on the CPU).
        num_threads: threads advancing the copies (IK, controls and physics; MuJoCo releases
            the GIL, so one thread's Python work overlaps another's physics): the calling
            thread advances one contiguous share of the copies, ``num_threads - 1`` pool
            threads the rest; 1 = serial. The result does not depend on it.
        pack (sequence of int, optional): a pack of seeds (spec section 12): the env holds
            ``len(pack) x num_envs`` copies, ``batch_size=[len(pack), num_envs]``, and copy
            ``i`` of row ``k`` is seeded as copy ``i`` of a single env with ``seed=pack[k]``
            (then ``seed`` must be None).
        **task_kwargs: task options (``reward_type``, ``distance_threshold``, ``goal_range``;
            the decoy's ``delta``, ``decoy_distance``, ...).

    Examples:
        >>> env = PandaBatchEnv("PandaReachDense", num_envs=4, seed=0)
        >>> td = env.rollout(50, break_when_any_done=False)
        >>> td["next", "truncated"][:, -1].all().item()
        True
    """

    def __init__(
        self,
        name: str,
        *,
        num_envs: int = 1,
        seed: int | None = None,
        device="cpu",
        num_threads: int = 1,
        pack=None,
        **task_kwargs,
    ):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if not isinstance(num_threads, int) or num_threads < 1:
            raise ValueError(f"num_threads must be an integer >= 1, got {num_threads!r}")
        batch_size = [num_envs]
        if pack is not None:
            pack = [int(s) for s in pack]
            if not pack or seed is not None:
                raise ValueError("pack needs at least one seed, and seed=None")
            batch_size = [len(pack), num_envs]
        self.task_name = name
        self.pack = pack
        num_envs = math.prod(batch_size)  # copies in all
        self.tasks = [make_task(name, **dict(task_kwargs)) for _ in range(num_envs)]
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        base = make_physics(self.tasks[0])
        self.physics = [base] + [base.copy(share_model=True) for _ in range(num_envs - 1)]
        self._model = base.model.ptr
        self._controller = self.tasks[0].controller(base.model.ptr)
        self._contact_address = contact_sensor_address(base.model.ptr)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        # The caller steps the first chunk itself: one pool hand-off per step, not two.
        self._pool = ThreadPoolExecutor(num_threads - 1) if num_threads > 1 else None
        self._num_threads = num_threads
        self._bind_views()
        self._make_specs()
        self.set_seed(seed)

    def _bind_views(self) -> None:
        # Views of the arrays a step reads and writes, taken once (MuJoCo's arrays live as
        # long as their MjData): no per-copy attribute lookups at every step. Each thread
        # advances its chunk of copies (a contiguous range): IK, controls and physics, so
        # that one thread's Python work overlaps the other's physics.
        self._model = self.physics[0].model.ptr
        self._datas = [p.data.ptr for p in self.physics]
        self._sensordata = [d.sensordata for d in self._datas]
        self._goal_pos = [d.mocap_pos[0] for d in self._datas]
        threads = self._num_threads if self._pool is not None else 1
        split = np.array_split(np.arange(len(self._datas)), threads)
        self._chunks = [c for c in split if len(c)]
        self._chunk_arms = [
            self._controller.bind([self._datas[i] for i in chunk]) for chunk in self._chunks
        ]

    _VIEWS = ("_model", "_datas", "_sensordata", "_goal_pos", "_chunks", "_chunk_arms", "_pool")

    def __getstate__(self):
        # Views do not survive a copy or a pickle (they would become arrays of their own,
        # tied to no MjData), nor does a thread pool: a copy takes fresh views of its own
        # physics and a pool of its own.
        state = self.__dict__.copy()
        state["_pooled"] = self._pool is not None
        for name in self._VIEWS:
            state.pop(name, None)
        return state

    def __setstate__(self, state) -> None:
        pooled = state.pop("_pooled")
        self.__dict__.update(state)
        self._pool = ThreadPoolExecutor(self._num_threads - 1) if pooled else None
        self._bind_views()

    @property
    def num_envs(self) -> int:
        """Copies in all (``K x num_envs`` in a pack)."""
        return len(self.tasks)

    def _make_specs(self) -> None:
        n = tuple(self.batch_size)
        obs = self._observe()
        self.observation_spec = Composite(
            {
                k: Unbounded((*n, obs[k].shape[-1]), dtype=torch.float32, device=self.device)
                for k in _OBS_KEYS
            },
            **{
                flag: Binary(n=1, shape=(*n, 1), dtype=torch.bool, device=self.device)
                for flag in self.tasks[0].flags
            },
            shape=n,
        )
        self.action_spec = Bounded(-1.0, 1.0, (*n, 3), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded((*n, 1), dtype=torch.float32, device=self.device)
        done = Categorical(2, (*n, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=done, terminated=done.clone(), truncated=done.clone(), shape=n
        )

    def _set_seed(self, seed: int | None) -> None:
        if self.pack is not None:
            if seed is not None:
                raise ValueError("a pack's copies are seeded by its seeds (pack=...), not seed")
            per_seed = self.batch_size[-1]
            seeds = [s for k in self.pack for s in copy_seeds(k, per_seed)]
        else:
            seeds = copy_seeds(seed, self.num_envs)
        for task, s in zip(self.tasks, seeds, strict=True):
            # Seeding only: the next reset draws each copy's first episode, as the first
            # reset of ``load(name, random=s)`` does.
            task._random = np.random.RandomState(s)

    def get_random_state(self) -> list:
        """The copies' task RandomState states (for checkpoints)."""
        return [task.random.get_state() for task in self.tasks]

    def set_random_state(self, states: list) -> None:
        """Restore what :meth:`get_random_state` returned."""
        if len(states) != self.num_envs:
            raise ValueError(f"expected {self.num_envs} random states, got {len(states)}")
        for task, state in zip(self.tasks, states, strict=True):
            task.random.set_state(state)

    def _reset_copies(self, idx: np.ndarray) -> None:
        for i in idx:
            physics, task = self.physics[i], self.tasks[i]
            with physics.reset_context():
                task.initialize_episode(physics)
        self._steps[idx] = 0

    def _observe(self) -> dict[str, np.ndarray]:
        # gather(self.physics)'s arrays, from the views
        return self.tasks[0].observe(np.stack(self._sensordata), np.stack(self._goal_pos))

    def _to_tensordict(self, obs, **extra) -> TensorDict:
        out = {k: torch.as_tensor(obs[k], dtype=torch.float32) for k in _OBS_KEYS}
        for flag in self.tasks[0].flags:  # success, and trapped or touching where the task has it
            out[flag] = torch.as_tensor(obs[flag])
        out.update(extra)
        shape = self.batch_size
        out = {k: v.reshape(*shape, *v.shape[1:]) for k, v in out.items()}
        return TensorDict(out, batch_size=shape, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            idx = tensordict["_reset"].reshape(self.num_envs).nonzero().squeeze(-1).cpu().numpy()
        else:
            idx = np.arange(self.num_envs)
        self._reset_copies(idx)
        zeros = torch.zeros((self.num_envs, 1), dtype=torch.bool)
        return self._to_tensordict(
            self._observe(), done=zeros, terminated=zeros.clone(), truncated=zeros.clone()
        )

    def _step_physics(self, idx) -> None:
        # dm_control's ``Physics.step`` (legacy_step, Euler-family integrators) without its
        # per-call Python wrapping: finish the step begun by the last mj_step1, take the
        # remaining substeps, then bring positions and velocities up to date; Push's contact
        # sensor holds its largest value over the substeps (as PandaPhysics does).
        model, datas, address = self._model, self._datas, self._contact_address
        for i in idx:
            step_holding_contacts(model, datas[i], N_SUB_STEPS, address)

    def _advance(self, k: int, action: np.ndarray) -> None:
        # Chunk k's control step: the IK targets of its copies (from their current state),
        # their controls, their physics.
        chunk, arm = self._chunks[k], self._chunk_arms[k]
        targets = self._controller.joint_targets(action[chunk[0] : chunk[-1] + 1], arm)
        for ctrl, q in zip(arm.ctrl, targets, strict=True):
            ctrl[:] = q
        self._step_physics(chunk)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        action = action.detach().cpu().numpy().astype(np.float64, copy=False)
        if self.pack is not None and action.shape == (*self.batch_size, 3):
            action = action.reshape(self.num_envs, 3)  # the copies in order, row by row
        action = check_action(action, self.num_envs)
        # The caller advances the first chunk, the pool the others (MuJoCo releases the GIL).
        futures = [self._pool.submit(self._advance, k, action) for k in range(1, len(self._chunks))]
        try:
            self._advance(0, action)
        finally:
            _join(futures)
        self._steps += 1
        obs = self._observe()
        if not np.isfinite(obs["observation"]).all():
            bad = np.flatnonzero(~np.isfinite(obs["observation"]).all(axis=1)).tolist()
            raise RuntimeError(f"physics diverged (non-finite state) in copies {bad}")
        reward = self.tasks[0].reward_of(obs)
        truncated = torch.as_tensor(self._steps >= EPISODE_STEPS)[:, None]
        return self._to_tensordict(
            obs,
            reward=torch.as_tensor(reward, dtype=torch.float32)[:, None],
            done=truncated,
            terminated=torch.zeros_like(truncated),
            truncated=truncated.clone(),
        )

    def physics_floor(self, steps: int) -> float:
        """Frames/s of these copies stepped by MuJoCo alone: ``steps`` x ``mj_step`` of the
        same substeps per copy, on the same threads and chunks, with no IK, observation,
        episode resets or TorchRL, the arm holding its controls (the floor of a training
        step's physics; Push's per-substep contact reads are left out too). Advances the
        copies' physics: measure on an env made for it."""
        import time

        import mujoco

        model, datas = self._model, self._datas

        def step(idx):
            for i in idx:
                mujoco.mj_step(model, datas[i], N_SUB_STEPS)

        start = time.perf_counter()
        for _ in range(steps):
            futures = [self._pool.submit(step, c) for c in self._chunks[1:]]
            try:
                step(self._chunks[0])
            finally:
                _join(futures)
        return steps * self.num_envs / (time.perf_counter() - start)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
            self._bind_views()  # one chunk: stepping on stays whole (serial)
        super().close(raise_if_closed=raise_if_closed)


def pack_physics_floor(
    name: str, *, num_envs: int, seeds: int, num_threads: int, steps: int
) -> float:
    """Frames/s of MuJoCo alone (:meth:`PandaBatchEnv.physics_floor`, ``steps`` control
    steps) on a fresh pack of ``seeds`` x ``num_envs`` copies of task ``name``, reset once and
    closed after (the benchmark's and the sweep estimate's floor)."""
    env = PandaBatchEnv(name, num_envs=num_envs, pack=list(range(seeds)), num_threads=num_threads)
    try:
        env.reset()
        return env.physics_floor(steps)
    finally:
        env.close()


def _join(futures) -> None:
    # Wait for every chunk before raising any chunk's error: none is left stepping.
    wait(futures)
    for future in futures:
        future.result()


def make_env(
    name: str, num_envs: int = 1, seed: int | None = None, device="cpu", **task_kwargs
) -> PandaBatchEnv:
    """The project's one entry point to the Panda suite: a batched TorchRL env.

    ``name`` in ``PandaReachDense``, ``PandaReach`` (sparse), ``PandaPushDense``, ``PandaPush``,
    ``PandaReachDecoyDense``, ``PandaReachDecoy``.
    """
    return PandaBatchEnv(name, num_envs=num_envs, seed=seed, device=device, **task_kwargs)
