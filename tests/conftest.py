import os

# Two threads for the C engine keeps CI's 2-core machine honest and tests reproducible.
os.environ.setdefault("CPGJAX_THREADS", "2")
# Offscreen rendering without a display (Mesa's EGL on a CPU machine).
os.environ.setdefault("MUJOCO_GL", "egl")
