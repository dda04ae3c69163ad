import os

# Runs in rliable's own environment (tests/test_rliable_reference.py calls it), not here.
collect_ignore = ["rliable_reference.py"]

# Headless rendering; tests never need a display.
os.environ.setdefault("MUJOCO_GL", "egl")

from torchrl_varcur.trainers import register_configs  # noqa: E402

register_configs()  # the schema and the variant / form tables, for compose() in tests
