"""The Panda arm suite on MuJoCo through dm_control, and its batched TorchRL env."""

import os

# Headless by default: dm_control picks its GL backend at import; without a display the
# GLFW default only warns. A user's own MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "egl")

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
