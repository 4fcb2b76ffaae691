"""Test settings: headless rendering unless the caller chose a GL backend."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
