import os

# Headless rendering; tests never need a display.
os.environ.setdefault("MUJOCO_GL", "egl")

from torchrl_varcur.trainers import register_configs  # noqa: E402

register_configs()  # the schema and the variant / form tables, for compose() in tests
