import os

# Two threads for the C engine keeps CI's 2-core machine honest and tests reproducible.
os.environ.setdefault("CPGJAX_THREADS", "2")
# Offscreen rendering without a display (Mesa's EGL on a CPU machine).
os.environ.setdefault("MUJOCO_GL", "egl")
# The console's remembered compile times (cpgjax.progress) go to a cache of the suite's own.
os.environ["XDG_CACHE_HOME"] = os.path.join(
    os.environ.get("TMPDIR", "/tmp"), f"cpgjax-test-cache-{os.getuid()}"
)


import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def resumes_exactly(tmp_path):
    """``check(configs, stop_after, **kw)``: a run stopped at ``stop_after`` and resumed
    ends with exactly the uninterrupted run's numbers; returns ``(whole, resumed)``."""
    from cpgjax import runner

    def check(configs, stop_after, **kw):
        whole = runner.run_group(configs, [0], tmp_path / "whole", **kw)
        with pytest.raises(runner.Interrupted):
            runner.run_group(configs, [0], tmp_path / "cut", stop_after=stop_after, **kw)
        resumed = runner.run_group(configs, [0], tmp_path / "cut", resume=True, **kw)
        for w, r in zip(whole, resumed, strict=True):
            np.testing.assert_array_equal(w.best, r.best)
            np.testing.assert_array_equal(w.best_params, r.best_params)
        return whole, resumed

    return check
