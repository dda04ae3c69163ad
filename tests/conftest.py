import os

# Headless rendering; tests never need a display.
os.environ.setdefault("MUJOCO_GL", "egl")
