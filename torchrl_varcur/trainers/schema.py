"""The training config's schema: typed dataclasses registered as Hydra structured configs.

``conf/config.yaml`` starts its defaults list with ``train_config`` (:class:`TrainConfig`),
so every YAML value and command-line override is checked against these types as Hydra
composes the config: an unknown choice (``env.name=PandaSlide``, ``form.placement=value``)
fails there, listing the valid ones. Each dataclass's ``__post_init__`` checks what its
own values mean (``lr > 0``, ``num_threads >= 1``); :func:`validate_config` adds the rules
across groups. The ``variant`` and ``form`` groups are the Python tables of
:mod:`torchrl_varcur.objectives.variants`, stored in the ``ConfigStore`` by
:func:`register_configs`; ``conf/`` holds only the env, PPO and logger presets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

from torchrl_varcur.checks import check_integer, check_number
from torchrl_varcur.envs.suite import TASKS
from torchrl_varcur.modules.models import POLICIES
from torchrl_varcur.objectives.variants import FORMS, KAPPA, VARIANTS, Choice, Form, Variant
from torchrl_varcur.records.labels import env_label

PandaTask = Choice("PandaTask", [(name, name) for name in TASKS])
Policy = Choice("Policy", [(name, name) for name in POLICIES])


class AdvantageScope(Choice):
    """Over what advantages are z-scored: the whole rollout (ours) or each worker's own
    steps (the thesis' AngoraPy)."""

    rollout = "rollout"
    worker = "worker"


class EvalAction(Choice):
    """The deterministic action of evaluations: the policy's mean (ours) or mode (AngoraPy)."""

    mean = "mean"
    mode = "mode"


class LoggerBackend(Choice):
    """TorchRL's loggers (``none``: only ``metrics.csv`` and ``summary.json``)."""

    csv = "csv"
    tensorboard = "tensorboard"
    wandb = "wandb"
    none = "none"


#: The decoy tasks' own keys (spec section 11), passed to ``PandaReachDecoy``.
DECOY_KEYS = ("delta", "delta_sparse", "decoy_distance", "goal_distance", "min_angle")


@dataclass
class EnvConfig:
    """The Panda task (``conf/env/``); the decoy tasks take ``delta`` (dense: the decoy is
    worth ``-delta``), ``delta_sparse``, the ``decoy_distance`` and ``goal_distance`` ranges
    ``[low, high]`` from the start and ``min_angle`` (degrees between their directions)."""

    name: PandaTask = MISSING
    num_threads: int = 1  # threads stepping the physics copies; the result does not depend on it
    delta: float | None = None
    delta_sparse: float | None = None
    decoy_distance: list[float] | None = None
    goal_distance: list[float] | None = None
    min_angle: float | None = None

    def __post_init__(self):
        self.name = PandaTask.parse(self.name, "env.name")
        check_integer(self.num_threads, "env.num_threads")
        given = [k for k in DECOY_KEYS if getattr(self, k) is not None]
        if given and "Decoy" not in self.name.value:
            raise ValueError(
                f"env.{given[0]} is a key of the decoy tasks (PandaReachDecoy*), not of "
                f"{self.name.value}"
            )
        sparse = not self.name.value.endswith("Dense")
        unused = "delta" if sparse else "delta_sparse"
        if getattr(self, unused) is not None:
            raise ValueError(
                f"env.{unused} is not used by {self.name.value}'s "
                f"{'sparse' if sparse else 'dense'} reward (it takes "
                f"env.{'delta_sparse' if sparse else 'delta'})"
            )
        if given:
            import numpy as np

            from torchrl_varcur.envs.suite import make_task

            # The task's own checks, and one draw of goal and decoy: impossible ranges fail
            # now, not at the first reset.
            task = make_task(self.name.value, **self.task_kwargs())
            try:
                task.sample_targets(np.random.RandomState(0))
            except RuntimeError as err:
                raise ValueError(f"env: {err}") from None

    def label(self) -> str:
        """The env a run is filed under: :func:`env_label`."""
        return env_label(self.name.value, self.task_kwargs())

    def task_kwargs(self) -> dict:
        """The task options this config sets (the decoy keys that are not None)."""
        out = {}
        for key in DECOY_KEYS:
            value = getattr(self, key)
            if value is not None:
                out[key] = list(value) if key.endswith("distance") else value
        return out


@dataclass
class PPOConfig:
    """PPO's hyperparameters (``conf/ppo/``: ``fast``, ``angorapy``)."""

    name: str = MISSING
    frames_per_cycle: int = MISSING
    epochs: int = MISSING
    minibatch_size: int = MISSING
    lr: float = MISSING
    adam_eps: float = 1e-5
    gamma: float = 0.99
    lmbda: float = 0.95
    kappa: float = KAPPA
    clip_epsilon: float = 0.2
    critic_coeff: float = 0.5
    clip_value: float | None = 0.2
    max_grad_norm: float | None = None
    normalize_advantage: bool = True
    advantage_norm_scope: AdvantageScope = AdvantageScope.rollout
    reset_per_cycle: bool = True
    obs_norm: bool = True
    obs_norm_every_step: bool = False  # AngoraPy: merge every step's inputs as they come
    obs_norm_raw_reset: bool = False  # AngoraPy: an episode's first input unnormalised
    reward_scaling: bool = True
    policy: Policy = MISSING
    policy_out_gain: float = 0.01  # orthogonal gain of the policy's last layer (AngoraPy: 1)
    num_cells: list[int] = field(default_factory=lambda: [64, 64])
    eval_action: EvalAction = EvalAction.mean

    def __post_init__(self):
        for key in ("frames_per_cycle", "epochs", "minibatch_size"):
            check_integer(getattr(self, key), f"ppo.{key}")
        if self.frames_per_cycle % self.minibatch_size:
            # A short last minibatch would take a full Adam step on a few samples; TorchRL's
            # samplers would drop or keep it by option. Refused: pick sizes that divide.
            raise ValueError(
                f"ppo.frames_per_cycle ({self.frames_per_cycle}) must be a multiple of "
                f"ppo.minibatch_size ({self.minibatch_size}): the last minibatch would hold "
                f"{self.frames_per_cycle % self.minibatch_size} samples and take a full step"
            )
        check_number(self.lr, "ppo.lr", low=0, strict_low=True)
        check_number(self.adam_eps, "ppo.adam_eps", low=0, strict_low=True)
        for key in ("gamma", "lmbda", "kappa"):
            check_number(getattr(self, key), f"ppo.{key}", low=0, high=1)
        check_number(self.clip_epsilon, "ppo.clip_epsilon", low=0, strict_low=True)
        check_number(self.critic_coeff, "ppo.critic_coeff", low=0)
        for key in ("clip_value", "max_grad_norm"):
            if getattr(self, key) is not None:
                check_number(getattr(self, key), f"ppo.{key}", low=0, strict_low=True)
        self.policy = Policy.parse(self.policy, "ppo.policy")
        self.advantage_norm_scope = AdvantageScope.parse(
            self.advantage_norm_scope, "ppo.advantage_norm_scope"
        )
        self.eval_action = EvalAction.parse(self.eval_action, "ppo.eval_action")
        check_number(self.policy_out_gain, "ppo.policy_out_gain", low=0, strict_low=True)
        if (self.obs_norm_every_step or self.obs_norm_raw_reset) and not self.obs_norm:
            raise ValueError("ppo.obs_norm_every_step / obs_norm_raw_reset need ppo.obs_norm=true")
        cells = list(self.num_cells)
        if not cells or any(isinstance(c, bool) or not isinstance(c, int) or c < 1 for c in cells):
            raise ValueError(
                f"ppo.num_cells must be a non-empty list of positive integers, got {cells}"
            )
        self.num_cells = cells


@dataclass
class LoggerConfig:
    """TorchRL logger under ``<run_dir>/logs`` (``conf/logger/``)."""

    backend: LoggerBackend = LoggerBackend.csv
    project: str = "torchrl_varcur"  # W&B project
    offline: bool = True  # W&B offline mode

    def __post_init__(self):
        self.backend = LoggerBackend.parse(self.backend, "logger.backend")


@dataclass
class TrainConfig:
    """The whole training config (``conf/config.yaml``)."""

    variant: Variant = MISSING
    form: Form = MISSING
    env: EnvConfig = MISSING
    ppo: PPOConfig = MISSING
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    seed: int = 0
    seeds: int = 1  # a pack: seeds seed .. seed + seeds - 1 in one process (spec section 12)
    processes: int = 1  # a pack's seeds split into this many parts, one process each
    cycles: int = MISSING
    num_envs: int = MISSING
    eval_every: int = 5
    eval_episodes: int = 32
    checkpoint_every: int = 5
    resume: Any = False  # false, true (the run directory), or a run directory
    torch_threads: int = 1
    progress: bool = True

    def __post_init__(self):
        check_integer(self.seed, "seed", low=0)
        for key in (
            "seeds",
            "processes",
            "cycles",
            "num_envs",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "torch_threads",
        ):
            check_integer(getattr(self, key), key)
        if not isinstance(self.resume, (bool, str)):
            raise ValueError(f"resume must be true, false or a run directory, got {self.resume!r}")
        if not isinstance(self.progress, bool):
            raise ValueError(f"progress must be true or false, got {self.progress!r}")


def resume_dir(resume, default: str) -> str:
    """``hydra.run.dir``: the run directory given as ``resume=<run dir>``, else ``default``."""
    return resume if isinstance(resume, str) and resume else default


def register_configs(store=None) -> None:
    """Register ``train_config`` (the schema) and the ``variant`` / ``form`` tables with Hydra,
    and the ``resume_dir`` resolver of ``conf/config.yaml``."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    store = store or ConfigStore.instance()
    store.store(name="train_config", node=TrainConfig)
    for name, variant in VARIANTS.items():
        store.store(group="variant", name=name, node=variant)
    for name, form in FORMS.items():
        store.store(group="form", name=name, node=form)
    if not OmegaConf.has_resolver("resume_dir"):
        OmegaConf.register_new_resolver("resume_dir", resume_dir)
