"""cpgjax: JAX-vectorised neuro-evolution of open-loop CPG-RBFN locomotion controllers."""

import os

# The warp backend allocates MJWarp's buffers outside JAX on the same GPU: JAX must not
# take 75% of the device's memory up front (set the variable yourself to override).
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
