"""The Panda arm suite on MuJoCo through dm_control, and its batched TorchRL env."""

from torchrl_varcur.envs.batched import PandaBatchEnv, copy_seeds, make_env
from torchrl_varcur.envs.suite import EPISODE_STEPS, TASKS, load
from torchrl_varcur.envs.tasks import PandaPhysics, PandaPush, PandaReach

__all__ = [
    "EPISODE_STEPS",
    "TASKS",
    "PandaBatchEnv",
    "PandaPhysics",
    "PandaPush",
    "PandaReach",
    "copy_seeds",
    "load",
    "make_env",
]
