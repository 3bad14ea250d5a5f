"""The tested set: constraints.txt pins what CI passed with, and an install outside it says so."""

import subprocess
import sys

from cpgjax import versions


def test_this_environment_is_the_tested_set():
    # CI installs with -c cpgjax/constraints.txt: a package that resolved elsewhere fails here,
    # named with both versions.
    assert versions.outside_tested() == []
    tested = versions.tested()
    for name in ("jax", "jaxlib", "numpy", "mujoco", "mujoco-mjx", "warp-lang", "evosax"):
        assert name in tested, f"{name} is not pinned in {versions.CONSTRAINTS}"


def test_outside_the_tested_set_is_named(monkeypatch):
    monkeypatch.setattr(versions, "tested", lambda: {"mujoco": "0.0.1", "jax": "0.0.2"})
    have = versions.installed("mujoco")
    assert f"mujoco {have} (tested: 0.0.1)" in versions.outside_tested()
    out = subprocess.run(
        [sys.executable, "-c", "import sys; from cpgjax import versions; "
         "versions.tested = lambda: {'mujoco': '0.0.1'}; sys.exit(versions.main())"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode == 1
    assert f"outside the tested set: mujoco {have} (tested: 0.0.1)" in out.stderr
    assert "mujoco-mjx" in out.stdout and "cpu_isa" in out.stdout


def test_change_names_what_can_change_the_numbers():
    a = {"python": "3.11.7", "mujoco": "4.0.1", "cpu": "one", "cpu_isa": "AVX512"}
    b = {"python": "3.11.7", "mujoco": "4.1.0", "cpu": "other", "cpu_isa": "AVX512"}
    assert versions.change(a, b) == ["mujoco 4.0.1 -> 4.1.0"]  # the CPU's name alone: no
    assert versions.change(a, {**a, "cpu_isa": "AVX2"}) == ["cpu_isa AVX512 -> AVX2"]
    assert versions.change(a, {**a, "evosax": "0.3.2"}) == ["evosax unrecorded -> 0.3.2"]


def test_history_after_resume(monkeypatch):
    now = {
        "python": "3.11.7",
        "mujoco": "4.1.0",
        "device": "cpu: cpu",
        "cpu": "C",
        "cpu_isa": "AVX2",
    }
    monkeypatch.setattr(versions, "record", lambda: dict(now))
    said = []
    first = versions.history_after_resume([], 0, "run", said.append)
    assert first == [{**now, "from_generation": 0}] and said == []
    assert versions.history_after_resume(first, 7, "run", said.append) == first and said == []
    moved = versions.history_after_resume([{**now, "cpu": "Other"}], 9, "run", said.append)
    assert moved == [{**now, "cpu": "Other"}, {**now, "from_generation": 9}] and said == []
    no_cpu = {k: v for k, v in now.items() if k != "cpu"}  # nothing says it was this host
    assert versions.same_host(now, now) and not versions.same_host(no_cpu, now)
    h = versions.history_after_resume([no_cpu], 5, "run", said.append)
    assert h == [no_cpu, {**now, "from_generation": 5}] and said == []
    older = [{**now, "mujoco": "4.0.1", "from_generation": 0}]
    h = versions.history_after_resume(older, 410, "results/x", said.append)
    assert h == [*older, {**now, "from_generation": 410}]
    assert said == [
        "cpgjax: results/x continues at generation 410 under other versions "
        "(mujoco 4.0.1 -> 4.1.0): a valid run, not a bit copy of an uninterrupted one"
    ]
    # a folder made before versions were recorded
    h = versions.history_after_resume([], 30, "old", said.append)
    assert h == [{**now, "from_generation": 30}] and "does not record the versions" in said[-1]


def test_cpu_isa_follows_the_xla_cap(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_max_isa=AVX")
    assert versions.cpu_isa() in ("AVX", "SSE4_2") or not versions.cpu_isa().isupper()
