"""Multi-host for real: `sphjax ensemble` as two processes on this machine (jax.distributed with
its coordinator on 127.0.0.1, CPU collectives through gloo), the members split across them, gives
the same ensemble.h5 as one process with two fake CPU devices; only process 0 writes.

The README ("Ensembles and devices") shows exactly these commands (`sphjax` is
`python -m sphjax_cli`)."""
import json
import os
import socket
import subprocess
import sys
import time

import h5py
import numpy as np

# 3 members over 2 devices: padded to 4, process 0 runs members 0 and 1, process 1 member 2
ARGS = ["ensemble", "still_tank", "--vary", "eps_xsph=0.1,0.3,0.5", "--set", "dp=0.05",
        "--set", "t_end=0.1", "--quiet"]
TIMEOUT_S = 300  # all three processes run at once (~30 s on 2 idle cores)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sphjax(args, cwd, env, log):
    with open(cwd / log, "w") as err:
        return subprocess.Popen([sys.executable, "-m", "sphjax_cli", *args], cwd=cwd, env=env,
                                stdout=subprocess.DEVNULL, stderr=err)


def _finish(procs, cwd, logs):
    """Wait for every process; the first failure or the deadline kills the others. Returns
    their stderr."""
    deadline = time.monotonic() + TIMEOUT_S
    try:
        while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
            if any(p.poll() not in (None, 0) for p in procs):
                break
            time.sleep(0.2)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()
    errs = [(cwd / log).read_text() for log in logs]
    assert all(p.returncode == 0 for p in procs), "\n".join(
        f"{log}: exit {p.returncode}\n{err[-1500:]}" for p, log, err in zip(procs, logs, errs))
    return errs


def test_two_processes_equal_one_process_with_two_devices(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    fake = dict(env, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    coordinator = f"127.0.0.1:{_free_port()}"
    logs = ["worker0.log", "worker1.log", "single.log"]
    procs = [_sphjax([*ARGS, "--coordinator", coordinator, "--num-processes", "2",
                      "--process-id", str(i), "--out", f"multi{i}"], tmp_path, env, logs[i])
             for i in range(2)]
    procs.append(_sphjax([*ARGS, "--out", "single"], tmp_path, fake, logs[2]))  # the reference
    errs = _finish(procs, tmp_path, logs)
    assert "process 1 of 2: members [2] done" in errs[1]
    assert "process 0 ran members [0, 1]" in errs[0]
    assert not (tmp_path / "multi1").exists()  # only process 0 writes
    multi, single = (json.loads((tmp_path / d / "ensemble.json").read_text())
                     for d in ("multi0", "single"))
    assert (multi["processes"], multi["devices"]) == (2, 2)
    assert (single["processes"], single["devices"]) == (1, 2)
    with h5py.File(tmp_path / "multi0" / "ensemble.h5") as a, \
            h5py.File(tmp_path / "single" / "ensemble.h5") as b:
        assert a.attrs["status"] == "complete" and a["position"].shape[:2] == (3, 3)
        for name in ("time", "position", "velocity", "density", "pressure"):
            np.testing.assert_array_equal(a[name][...], b[name][...], err_msg=name)
        # the members differ (eps_xsph really reached each process's members)
        assert not np.array_equal(a["velocity"][0, -1], a["velocity"][2, -1])


def test_distributed_flags_refused_with_one_line():
    from sphjax import distributed
    from sphjax.case import CaseError

    for bad, word in [(("127.0.0.1:1234", 2, None), "go together"),
                      (("127.0.0.1", 2, 0), "HOST:PORT"), (("localhost:99999", 2, 0), "HOST:PORT"),
                      (("127.0.0.1:1234", 0, 0), "--num-processes 0"),
                      (("127.0.0.1:1234", 2, 2), "--process-id 2: must be in 0..1")]:
        try:
            distributed.initialize(*bad)
        except CaseError as e:
            assert word in str(e) and "\n" not in str(e), str(e)
        else:
            raise AssertionError(bad)
    distributed.initialize(None, None, None)  # one process: nothing to do
