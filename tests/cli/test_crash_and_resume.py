"""Runs that survive being killed: SIGKILL at random moments (one of them in the middle of a
frame's write) leaves a run.h5 that opens and holds exactly the frames completed before it;
`sphjax run --resume` goes on from there and ends with the frames of an uninterrupted run, bit
for bit; SIGTERM and Ctrl-C end a run cleanly; a resume of a finished run does nothing, one
whose case file changed is refused naming the key."""
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphjax import checkpoint, io
from sphjax_cli import main

CASE = ["lab_gate", "--set", "dp=0.02", "--set", "t_end=0.6", "--quiet"]
FIELDS = ("time", "position", "velocity", "density", "pressure")
# a run whose every frame's write pauses between its fields: a kill then lands inside a frame
SLOW_WRITE = """
import sys, time
import sphjax.io as io
append = io._append
def slow(ds, rows):
    append(ds, rows)
    if ds.name == "/velocity":
        print("mid-write", ds.shape[0] - 1, flush=True)  # the frame being written
        time.sleep(0.3)
io._append = slow
import sphjax_cli
sys.exit(sphjax_cli.main(sys.argv[1:]))
"""


def _start(args, slow=False):
    code = ["-c", SLOW_WRITE] if slow else ["-m", "sphjax_cli"]
    return subprocess.Popen([sys.executable, *code, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_frame(out: Path, frame: int, proc, timeout=120):
    """Until the run in `out` has saved the carry of `frame` (a guard against a hung run,
    not a timing: past `timeout` s the test errs)."""
    deadline = time.monotonic() + timeout
    while (checkpoint.frame_of(out) or -1) < frame:
        assert proc.poll() is None, proc.stderr.read()
        if time.monotonic() > deadline:
            proc.kill()
            raise TimeoutError(f"{out}: no carry of frame {frame} within {timeout} s")
        time.sleep(0.02)


def _frames(path):
    run = io.read_run(path)  # read_run: the complete frames only
    with io.open_run(path) as f:
        raw = {k: f[k][:len(run["time"])] for k in FIELDS}
    return raw, run["attrs"]["status"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("uninterrupted")
    assert main(["run", *CASE, "--out", str(out)]) == 0
    with h5py.File(out / "run.h5") as f:
        return {k: f[k][()] for k in FIELDS}


def _same_as_reference(raw, reference, n):
    for k in FIELDS:
        assert np.array_equal(raw[k], reference[k][:n]), k


def test_sigkill_at_random_moments_keeps_every_complete_frame_and_resume_is_bit_for_bit(
        tmp_path, reference):
    out = tmp_path / "run"
    n_frames = len(reference["time"])
    rng = random.Random(int(os.environ.get("SPHJAX_KILL_SEED", "20261225")))
    targets = sorted(rng.sample(range(2, n_frames - 3), 5))  # five kills, later each time
    for i, target in enumerate(targets):
        args = (["run", *CASE, "--out", str(out)] if i == 0 else
                ["run", "--resume", str(out), "--quiet"])
        mid_write = i == 2  # this one inside a frame's write (after /velocity, before /time)
        proc = _start(args, slow=mid_write)
        _wait_for_frame(out, target, proc)
        if mid_write:
            while not (line := proc.stdout.readline().split())[1:] or int(line[1]) <= target:
                pass
        else:
            time.sleep(rng.uniform(0.0, 0.3))  # anywhere in a later frame
        proc.kill()
        proc.wait()
        raw, status = _frames(out / "run.h5")
        n = len(raw["time"])
        assert status == "running"  # killed: never closed
        # the carry follows its frame: a kill between the two leaves it one frame behind
        assert n >= target + 1 and n - (checkpoint.frame_of(out) + 1) in (0, 1)
        _same_as_reference(raw, reference, n)
        if mid_write:  # the cut-off frame's fields are on disk, one row past /time
            with io.open_run(out / "run.h5") as f:
                assert f["velocity"].shape[0] == n + 1 and f["time"].shape[0] == n
    assert main(["plot", str(out)]) == 0  # a killed run's file is plotted from its frames
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    with h5py.File(out / "run.h5") as f:  # closed cleanly: a plain open
        assert f.attrs["status"] == "complete"
        _same_as_reference({k: f[k][()] for k in FIELDS}, reference, n_frames)
    assert not (out / checkpoint.NAME).exists()


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_and_ctrl_c_finish_the_frame_close_the_file_and_say_so(tmp_path, sig, code,
                                                                       reference):
    out = tmp_path / "run"
    proc = _start(["run", *CASE, "--out", str(out)])
    _wait_for_frame(out, 3, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    assert f"{signal.Signals(sig).name}: stopping after the frame in progress" in err
    with h5py.File(out / "run.h5") as f:  # closed: opens without the SWMR reader
        status = f.attrs["status"]
        n = f["time"].shape[0]
        assert status == f"interrupted at t = {f['time'][-1]:.6g} s ({signal.Signals(sig).name})"
        _same_as_reference({k: f[k][()] for k in FIELDS}, reference, n)
    assert f"go on with `sphjax run --resume {out}`" in err
    assert 4 <= n < len(reference["time"])


def test_a_resume_of_a_finished_run_does_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "still_tank", "--set", "dp=0.05", "--set", "t_end=0.1", "--quiet",
                 "--out", str(out)]) == 0
    before = (out / "run.h5").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["run", "--resume", str(out)]) == 0
    assert "the run is complete (still_tank, t_end = 0.1 s; nothing to resume)" in \
        capsys.readouterr().err
    assert (out / "run.h5").stat().st_mtime_ns == before


def test_a_resume_whose_case_changed_is_refused_naming_the_key(tmp_path, capsys):
    case = tmp_path / "tank.toml"
    case.write_text((Path(__file__).parents[2] / "cases" / "still_tank.toml").read_text())
    out = tmp_path / "run"
    proc = _start(["run", str(case), "--set", "dp=0.05", "--set", "t_end=2.0", "--quiet",
                   "--out", str(out)])
    _wait_for_frame(out, 1, proc)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=120)
    case.write_text(case.read_text().replace("alpha = 0.02", "alpha = 0.03", 1))
    capsys.readouterr()
    assert main(["run", "--resume", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert err.startswith(f"error: --resume: alpha = 0.03 in the case file {case}")
    assert "but the run was made with alpha = 0.02" in err
    # a --set given beside --resume, on top of the run's own, must not change the run either
    case.write_text(case.read_text().replace("alpha = 0.03", "alpha = 0.02", 1))
    assert main(["run", "--resume", str(out), "--set", "t_end=3.0"]) == 2
    assert capsys.readouterr().err.startswith("error: --resume: t_end = 3.0 in the CASE and --set")


def test_two_runs_into_one_folder_the_second_is_refused_and_changes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    proc = _start(["run", *CASE, "--out", str(out)])
    _wait_for_frame(out, 1, proc)
    capsys.readouterr()
    assert main(["run", "still_tank", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "in use by another sphjax run" in err and err.count("\n") == 1
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    with h5py.File(out / "run.h5") as f:
        assert f.attrs["status"] == "complete" and "lab_gate" in f.attrs["case_source"]


def test_a_resumed_runs_probes_equal_an_uninterrupted_runs(tmp_path, capsys):
    """Gauges and sensors (every step's samples, kept every k-th): the samples of the frame a
    kill cut off are left out, and the resume's probes.csv equals the uninterrupted run's."""
    args = ["dam_break_lobovsky", "--set", "dp=0.04", "--set", "t_end=0.3", "--quiet"]
    ref, out = tmp_path / "uninterrupted", tmp_path / "killed"
    assert main(["run", *args, "--out", str(ref)]) == 0
    proc = _start(["run", *args, "--out", str(out)])
    _wait_for_frame(out, 3, proc)
    proc.kill()
    proc.wait()
    probes = io.read_run(out / "run.h5")["probes"]
    with io.open_run(out / "run.h5") as f:
        t_last, dt = f["time"][-1], f.attrs["dt"]  # (t_last: float32, as the run's)
    assert abs(probes["time"][-1] - t_last) < 0.5 * dt  # up to the last complete frame
    capsys.readouterr()
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert "(resumed after frame" in capsys.readouterr().err
    assert (out / "probes.csv").read_text() == (ref / "probes.csv").read_text()
    with h5py.File(ref / "run.h5") as a, h5py.File(out / "run.h5") as b:
        for name in a["probes"]:
            assert np.array_equal(a["probes"][name][()], b["probes"][name][()]), name
