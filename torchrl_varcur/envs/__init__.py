"""The Panda arm suite on MuJoCo through dm_control, and its batched TorchRL env.

Its names load on first use (PEP 562), so that ``torchrl_varcur.envs.constants`` (the
decoy tasks' numbers, which run records are labelled against) imports without MuJoCo.
"""

import importlib
import os

# Headless by default: dm_control picks its GL backend at import; without a display the
# GLFW default only warns. A user's own MUJOCO_GL wins.
os.environ.setdefault("MUJOCO_GL", "egl")

_WHERE = {
    "PandaBatchEnv": "batched",
    "copy_seeds": "batched",
    "make_env": "batched",
    "pack_physics_floor": "batched",
    "EPISODE_STEPS": "suite",
    "TASKS": "suite",
    "load": "suite",
    "PandaPhysics": "tasks",
    "PandaPush": "tasks",
    "PandaReach": "tasks",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = sorted(_WHERE)
