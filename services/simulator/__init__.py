"""The simulator service and its worlds.

MuJoCo reads ``MUJOCO_GL`` when it is first imported; every module of this package imports
through here, so offscreen software rendering (EGL, Mesa) is chosen in this one place unless
the process chose a backend itself.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
