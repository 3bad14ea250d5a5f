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

# The files in the order pytest-xdist hands them to its workers (a file per worker,
# ``--dist loadfile``; pyproject keeps this order with ``--no-loadscope-reorder``): the
# longest first, so that the two workers of a 2-core host end together instead of one
# waiting on the other's last long file.  Seconds: one worker's share on CPU-2
# (2026-12-18); an unlisted file goes after these.  Only the order changes, not the tests.
LONGEST_FIRST = {
    "test_trainer.py": 226, "test_cli.py": 134, "test_reliability.py": 129,
    "test_distributed.py": 113, "test_halfcheetah.py": 86, "test_warp.py": 84,
    "test_morphologies.py": 83, "test_study.py": 76, "test_protocol_switches.py": 71,
    "test_strategies.py": 71, "test_config.py": 56, "test_bodies.py": 45,
    "test_replay.py": 39, "test_width.py": 30, "test_notebook.py": 28,
    "test_algorithms.py": 22, "test_report.py": 18, "test_progress.py": 16,
}  # fmt: skip


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: -LONGEST_FIRST.get(item.path.name, 0))  # stable in a file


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
