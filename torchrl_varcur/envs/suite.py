"""The Panda suite as ``dm_control.rl.control.Environment`` factories.

Control at 25 Hz (20 substeps of 2 ms) and 50-step episodes that end by truncation, as in
panda-gym (no success termination: 2.0.4's episodes, not v3's). ``TASKS`` maps the public names to (task class, reward type).
"""

from __future__ import annotations

from dm_control.rl import control

from torchrl_varcur.envs.panda_model import build_scene
from torchrl_varcur.envs.tasks import (
    CONTROL_TIMESTEP,
    EPISODE_STEPS,
    N_SUB_STEPS,
    PandaPhysics,
    PandaPush,
    PandaReach,
    PandaReachDecoy,
)

_DEFAULT_TIME_LIMIT = EPISODE_STEPS * CONTROL_TIMESTEP

TASKS = {
    "PandaReachDense": (PandaReach, "dense"),
    "PandaReach": (PandaReach, "sparse"),
    "PandaPushDense": (PandaPush, "dense"),
    "PandaPush": (PandaPush, "sparse"),
    "PandaReachDecoyDense": (PandaReachDecoy, "dense"),
    "PandaReachDecoy": (PandaReachDecoy, "sparse"),
}


def make_task(name: str, random=None, **task_kwargs) -> PandaReach:
    """The ``Task`` for a suite name (one of ``TASKS``)."""
    if name not in TASKS:
        raise ValueError(f"unknown Panda task {name!r}; choose one of {sorted(TASKS)}")
    cls, reward_type = TASKS[name]
    return cls(
        reward_type=task_kwargs.pop("reward_type", reward_type), random=random, **task_kwargs
    )


def make_physics(task: PandaReach) -> PandaPhysics:
    """Compile the task's scene (the cube only for Push, the decoy only for ReachDecoy)."""
    return PandaPhysics.from_mjcf_model(
        build_scene(with_cube=task.with_cube, with_decoy=task.with_decoy)
    )


def load(name: str, random=None, environment_kwargs=None, **task_kwargs) -> control.Environment:
    """A dm_control environment for a suite name; ``random`` seeds the task's RandomState."""
    task = make_task(name, random=random, **task_kwargs)
    kwargs = {
        "time_limit": _DEFAULT_TIME_LIMIT,
        "n_sub_steps": N_SUB_STEPS,
        **(environment_kwargs or {}),
    }
    return control.Environment(make_physics(task), task, **kwargs)


def reach(reward_type: str = "dense", random=None, environment_kwargs=None) -> control.Environment:
    """PandaReach (dense or sparse) as a dm_control environment."""
    return load("PandaReachDense", random, environment_kwargs, reward_type=reward_type)


def push(reward_type: str = "dense", random=None, environment_kwargs=None) -> control.Environment:
    """PandaPush (dense or sparse) as a dm_control environment."""
    return load("PandaPushDense", random, environment_kwargs, reward_type=reward_type)
