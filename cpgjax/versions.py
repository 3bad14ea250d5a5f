"""What made a run: the versions of the packages that compute its numbers, and the machine.

A run's numbers are a function of its configuration *and* of these: MuJoCo's C engine,
MuJoCo Warp and MJX change their arithmetic between releases, and XLA compiles float32
code for the host's vector instruction set (a wider one sums in another order).  Every
checkpoint and run summary records :func:`record`; a resume under another record says so
in one line (:func:`change`) and goes on: the run is then valid, but not a bit copy.

The *tested set* is ``constraints.txt`` beside this module: the exact versions CI installed
and passed with.  ``python -m cpgjax.versions`` prints this environment's record and exits
1, naming each package, when a key package lies outside it.
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import re
import sys
from pathlib import Path

CONSTRAINTS = Path(__file__).with_name("constraints.txt")

PACKAGES = (
    "jax",
    "jaxlib",
    "numpy",
    "mujoco",
    "mujoco-mjx",
    "warp-lang",
    "gymnasium",
    "orbax-checkpoint",
    "optax",
    "evosax",
)
"""The packages whose versions a run records and the check holds to the tested set."""

NUMERIC = ("python", *(p for p in PACKAGES if p != "orbax-checkpoint"), "device", "cpu_isa")
"""The entries of a record that can change a run's numbers (``cpu`` names the model only;
the checkpoint library stores the numbers, it does not make them)."""


def installed(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def tested() -> dict[str, str]:
    """``{package: version}`` of the tested set (``constraints.txt``), names normalised."""
    out = {}
    for line in CONSTRAINTS.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s;#]+)", line.strip())
        if m:
            out[_norm(m[1])] = m[2]
    return out


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def outside_tested() -> list[str]:
    """Each installed key package whose version is not the tested one, as
    ``"mujoco 4.2.0 (tested: 4.1.0)"``; empty when the environment is the tested set."""
    want = tested()
    out = []
    for name in PACKAGES:
        have, ok = installed(name), want.get(_norm(name))
        if have is not None and ok is not None and have != ok:
            out.append(f"{name} {have} (tested: {ok})")
    return out


def cpu_isa() -> str:
    """The widest x86 vector ISA that XLA compiles CPU code for here: the host's, capped by
    ``XLA_FLAGS=--xla_cpu_max_isa=...`` where set (``AVX512``, ``AVX2``, ``AVX``, ``SSE4_2``;
    the machine's architecture elsewhere)."""
    machine = platform.machine().lower()
    if machine not in ("x86_64", "amd64"):
        return machine
    flags = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    order = ["SSE4_2", "AVX", "AVX2", "AVX512"]
    have = {"sse4_2": "SSE4_2", "avx": "AVX", "avx2": "AVX2", "avx512f": "AVX512"}
    native = max((order.index(v) for k, v in have.items() if k in flags), default=-1)
    cap = re.search(r"--xla_cpu_max_isa=([A-Za-z0-9_]+)", os.environ.get("XLA_FLAGS", ""))
    if cap:
        name = cap[1].upper()
        limit = next((i for i, v in enumerate(order) if name.startswith(v)), len(order) - 1)
        if name.startswith("AVX512"):
            limit = order.index("AVX512")
        native = min(native, limit)
    return order[native] if native >= 0 else "x86_64"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def record() -> dict[str, str]:
    """This process's record: python, each key package (absent ones left out), the device
    JAX computes on, the CPU model and the ISA XLA compiles for."""
    import jax

    d = jax.devices()[0]
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        v = installed(name)
        if v is not None:
            out[name] = v
    out["device"] = f"{d.platform}: {d.device_kind}"
    out["cpu"] = cpu_model()
    out["cpu_isa"] = cpu_isa()
    return out


def change(before: dict, after: dict) -> list[str]:
    """What differs between two records in what can change the numbers, as
    ``"mujoco 4.0.1 -> 4.1.0"``; a record without an entry says ``unrecorded``."""
    out = []
    for key in NUMERIC:
        a, b = before.get(key, "unrecorded"), after.get(key, "unrecorded")
        if a != b and not (a == "unrecorded" and b == "unrecorded"):
            out.append(f"{key} {a} -> {b}")
    return out


def same_host(before: dict, after: dict) -> bool:
    """Whether two records name one host: nothing that can change the numbers differs
    (:func:`change`) and the CPU model is the same; a record without a CPU model is
    another host (nothing says it was this one)."""
    cpu = before.get("cpu")
    return not change(before, after) and cpu is not None and cpu == after.get("cpu")


def history_after_resume(history: list[dict], generation: int, where: str, echo=print) -> list:
    """The run's list of records (each with ``from_generation``) once it continues here at
    ``generation``: the last one if nothing changed, else one more, and a line saying what
    changed where it can change the numbers (another CPU model alone, or a record without
    one, is recorded silently: it says which host trained which generations)."""
    now = {**record(), "from_generation": int(generation)}
    if not history:
        if generation > 0:
            echo(
                f"cpgjax: {where} does not record the versions of its first {generation} "
                f"generations; continuing under {short(now)}"
            )
        return [now]
    if same_host(history[-1], now):
        return list(history)
    diff = change(history[-1], now)
    if not diff:
        return [*history, now]
    echo(
        f"cpgjax: {where} continues at generation {generation} under other versions "
        f"({'; '.join(diff)}): a valid run, not a bit copy of an uninterrupted one"
    )
    return [*history, now]


def short(rec: dict) -> str:
    """``"mujoco 4.1.0, mujoco-mjx 4.1.0, jax 0.10.2, cpu: AVX2"``: the record in a line."""
    keys = ("mujoco", "mujoco-mjx", "warp-lang", "jax")
    parts = [f"{k} {rec[k]}" for k in keys if k in rec]
    return ", ".join([*parts, f"{rec.get('device', '?')}", f"ISA {rec.get('cpu_isa', '?')}"])


def describe(history: list[dict]) -> str:
    """A run's version history in a line (``unrecorded to generation 410; from 410: mujoco
    4.1.0, ...``); ``unrecorded`` where it has none."""
    if not history:
        return "unrecorded"
    first = history[0].get("from_generation", 0)
    out = [] if first == 0 else [f"unrecorded to generation {first}"]
    for r in history:
        g = r.get("from_generation", 0)
        out.append(("" if g == 0 else f"from {g}: ") + short(r))
    return "; ".join(out)


def main(argv=None) -> int:
    rec = record()
    width = max(map(len, rec))
    for k, v in rec.items():
        print(f"{k:<{width}}  {v}")
    bad = outside_tested()
    if bad:
        print(
            f"outside the tested set: {', '.join(bad)}; the tested set: "
            f"pip install -e '.[test]' -c {CONSTRAINTS}",
            file=sys.stderr,
        )
        return 1
    print("every key package is the tested version")
    return 0


if __name__ == "__main__":
    sys.exit(main())
