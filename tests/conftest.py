import os

# Two threads for the C engine keeps CI's 2-core machine honest and tests reproducible.
os.environ.setdefault("CPGJAX_THREADS", "2")
