"""CoachLab core: simulation, control and learning; never imports server."""

import os

# Headless by default: MuJoCo picks its GL backend when first imported, so this must
# run before anything imports mujoco. Set MUJOCO_GL yourself to use a display.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
