"""Sharded and multi-process runs against the single-device, single-process run.

Each generation's numbers agree to float32 rounding (the partitioned program may round
differently); evolution amplifies such differences over many generations, so the runs
are compared over the first generations.
"""

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

ENV = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")

RUN = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from cpgjax import distributed, experiments, runner
    from cpgjax.config import Execution
    args = json.loads(sys.argv[1])
    if args.get("coordinator"):
        distributed.initialize(args["coordinator"], args["n"], args["pid"])
    out = {}
    for devices in args["devices"]:  # several: one process, one trace of the programs
        for alg in args["algorithms"]:
            cfg = experiments.config("alternating_noisy", alg, generations=2,
                                     steps=args["steps"], backend=args["backend"])
            path = __import__("pathlib").Path(args["dir"]) / f"{alg}-{devices}"
            r = runner.run(cfg, [0, 1, 2, 3], path,
                           execution=Execution(devices=devices, chunk=1))
            out.setdefault(str(devices), {})[alg] = {
                "best": r.best.tolist(), "params": r.best_params.tolist()}
    if distributed.is_main():
        print("RESULT" + json.dumps(out))
    """
)


def _run(tmp_path, name, devices, backend="mujoco", algorithms=("ea", "pibb"), steps=30, **mh):
    devices = list(devices) if isinstance(devices, tuple) else [devices]
    args = {"dir": str(tmp_path / name), "devices": devices, "backend": backend, **mh}
    args = json.dumps(dict(args, algorithms=list(algorithms), steps=steps))
    return subprocess.Popen(
        [sys.executable, "-c", RUN, args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _result(proc):
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    line = next(x for x in out.splitlines() if x.startswith("RESULT"))
    return json.loads(line[6:])


def _close(a, b):
    for alg in a:
        np.testing.assert_allclose(
            np.array(a[alg]["best"])[:, 0], np.array(b[alg]["best"])[:, 0], rtol=1e-4
        )
        np.testing.assert_allclose(
            np.array(a[alg]["params"]), np.array(b[alg]["params"]), rtol=1e-3, atol=1e-3
        )


@pytest.mark.slow
def test_sharded_over_four_devices_equals_one_device(tmp_path):
    # sharding is for backends that run inside XLA (mjx); the callback backends refuse it
    both = _result(_run(tmp_path, "both", (1, 4), backend="mjx", algorithms=("pibb",), steps=10))
    _close(both["1"], both["4"])


def test_callback_backends_refuse_sharding(tmp_path):
    from cpgjax import experiments, runner
    from cpgjax.config import Execution

    cfg = experiments.config("nominal", "pibb", generations=1, steps=5, backend="mujoco")
    with pytest.raises(runner.RunError, match="devices=4 shards seeds over devices"):
        runner.run_group([cfg, cfg], [0, 1, 2, 3], tmp_path / "x", execution=Execution(devices=4))


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_on_localhost_equal_one(tmp_path):
    single = _result(_run(tmp_path, "single", 1))["1"]
    addr = f"127.0.0.1:{_free_port()}"
    procs = [_run(tmp_path, "multi", 1, coordinator=addr, n=2, pid=i) for i in range(2)]
    multi = _result(procs[0])["1"]
    out, err = procs[1].communicate(timeout=600)
    assert procs[1].returncode == 0, err[-3000:]
    assert "RESULT" not in out  # only process 0 reports
    _close(single, multi)
    # process 0 wrote the checkpoint holding every seed
    assert (tmp_path / "multi" / "ea-1").exists()
