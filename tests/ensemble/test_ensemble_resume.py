"""`sphjax ensemble --resume DIR`: an ensemble stopped (SIGKILL) goes on from its last
complete frame with every member it had, and ends with the frames of an uninterrupted one, bit
for bit; a resume of a finished ensemble does nothing."""
import subprocess
import sys
import time

import h5py
import numpy as np

from sphjax import checkpoint, io
from sphjax_cli import main

ARGS = ["lab_gate", "--set", "dp=0.04", "--set", "t_end=0.6", "--vary",
        "gate.speed=0.4,0.8", "--quiet"]
FIELDS = ("time", "position", "velocity", "density", "pressure")


def test_a_killed_ensemble_resumes_bit_for_bit_and_a_finished_one_does_nothing(tmp_path,
                                                                               capsys):
    ref = tmp_path / "uninterrupted"
    assert main(["ensemble", *ARGS, "--out", str(ref)]) == 0
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "sphjax_cli", "ensemble", *ARGS, "--out",
                             str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120  # a guard against a hung ensemble, not a timing
    while (checkpoint.frame_of(out) or -1) < 4:
        assert proc.poll() is None, proc.stderr.read()
        if time.monotonic() > deadline:
            proc.kill()
            raise TimeoutError(f"{out}: no carry of frame 4 within 120 s")
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    with io.open_run(out / "ensemble.h5") as f:  # the killed file opens, its frames complete
        n = f["time"].shape[0]
        assert f.attrs["status"] == "running" and n >= 5
    assert main(["ensemble", "--resume", str(out), "--quiet"]) == 0
    with h5py.File(ref / "ensemble.h5") as a, h5py.File(out / "ensemble.h5") as b:
        assert b.attrs["status"] == "complete"
        for k in FIELDS:
            assert np.array_equal(a[k][()], b[k][()]), k
    capsys.readouterr()
    assert main(["ensemble", "--resume", str(out)]) == 0
    assert "the ensemble is complete (2 members of lab_gate; no member left to run)" in \
        capsys.readouterr().err
