"""Faults tried on purpose (BENCHMARKS.md, "Faults tried on purpose"): a full disk during a
run, an output folder that cannot be written, a neighbour list that overflows every frame, NaN
put into one particle in the middle of a run. (Two runs into one folder, SIGKILL and SIGTERM:
tests/cli/test_crash_and_resume.py; a fit whose trial goes unstable: tests/calibrate.)"""
import errno
import os
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphjax import case, checkpoint, io, neighbors, rollout
from sphjax.step import neighbor_search
from sphjax_cli import main

TANK = ["still_tank", "--set", "dp=0.05", "--set", "t_end=0.3", "--quiet"]


def test_a_full_disk_stops_the_run_with_one_line_and_keeps_its_frames(tmp_path, monkeypatch,
                                                                      capsys):
    """The write of frame 3 fails as h5py fails on a full disk (OSError ENOSPC from the
    write): exit code 4, one line naming the file, the frame and the reason, and the three
    complete frames readable."""
    append = io._append

    def full(ds, rows):
        if ds.name == "/position" and ds.shape[0] == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        append(ds, rows)

    monkeypatch.setattr(io, "_append", full)
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        main(["run", *TANK, "--out", str(out)])
    assert stop.value.code == 4
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"error: writing frame 3 to {out / 'run.h5'} failed: [Errno 28] No "
                          f"space left on device. The 3 complete frame(s) are kept")
    run = io.read_run(out / "run.h5")
    assert len(run["time"]) == 3 and run["attrs"]["status"].startswith("writing frame 3")
    assert (out / checkpoint.NAME).exists()  # freed space: the run can be resumed


def test_an_output_folder_that_cannot_be_written_is_refused_before_the_run(tmp_path, capsys):
    """Checked by writing there (root's os.access says yes to anything): for root a folder
    under /proc, for others one without write permission."""
    if os.geteuid() == 0:
        target = Path("/proc/sphjax-run")
    else:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        target = locked / "run"
    assert main(["run", *TANK, "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not writable" in err and not target.exists()


def test_a_list_that_overflows_every_frame_grows_bounded_then_stops_with_a_message(
        monkeypatch, capsys):
    """Every frame's first chunk is made to report an overflow: the run reallocates once a
    frame, then stops at the run's bound with an Overflow that says why, not in a loop."""
    monkeypatch.setattr(rollout, "MAX_RUN_REALLOCATIONS", 4)
    calls = {"n": 0}
    real = neighbors.overflowed

    def every_first(nbrs):
        calls["n"] += 1
        return real(nbrs) or calls["n"] % 2 == 1  # the first try of every frame

    monkeypatch.setattr(neighbors, "overflowed", every_first)
    cfg = case.load("still_tank", ["dp=0.05", "t_end=0.5"])
    scene, particles, params = case.build(cfg)
    with pytest.raises(rollout.Overflow) as stop:
        rollout.simulate(scene, particles, params, progress=False)
    assert "after 4 reallocations in this run (at most 4)" in str(stop.value)
    assert "particles keep packing closer" in str(stop.value)
    assert capsys.readouterr().err.count("neighbour list overflow at frame") == 4


def test_nan_put_into_one_particle_mid_run_is_excluded_and_the_run_goes_on(tmp_path, capsys,
                                                                          monkeypatch):
    """A run sent SIGTERM once its frame 2 is written stops there; its carry is edited
    (particle 5's velocity NaN) and resumed: the particle is excluded at the next step and the
    run completes, the other particles finite and in the tank."""
    import signal

    out = tmp_path / "run"
    args = ["dam_break", "--set", "dp=0.1", "--set", "t_end=0.25", "--set",
            "output_interval=0.05", "--quiet", "--out", str(out)]
    write = io.RunWriter.write

    def then_sigterm(self, state, exclusions=()):
        write(self, state, exclusions)
        if len(self.times) == 3:
            os.kill(os.getpid(), signal.SIGTERM)  # the run's own handler takes it

    monkeypatch.setattr(io.RunWriter, "write", then_sigterm)
    with pytest.raises(SystemExit) as stop:
        main(["run", *args])
    assert stop.value.code == 143
    monkeypatch.undo()
    cfg = case.load("dam_break", ["dp=0.1", "t_end=0.25", "output_interval=0.05"])
    scene, particles, _ = case.build(cfg)
    template = neighbor_search(scene).allocate(rollout.initial_state(scene, particles).position)
    carry = checkpoint.load(out, template)
    assert carry["frame"] == 2
    state = carry["state"]
    state = state.replace(velocity=state.velocity.at[5].set(np.nan))
    checkpoint.save(out, 2, state, carry["nbrs"], exclusions=carry["exclusions"],
                    counters=carry["counters"])
    capsys.readouterr()
    assert main(["run", "--resume", str(out), "--quiet"]) == 0
    assert "excluded particle 5 (water)" in capsys.readouterr().err
    with h5py.File(out / "run.h5") as f:
        assert f.attrs["status"] == "complete"
        table = f["exclusions"][()]
        assert table.shape == (1, 6) and int(table[0, 0]) == 5
        assert 0.1 < table[0, 1] <= 0.1 + 2 * f.attrs["dt"]
        active = f["active"][()]
    assert active[2].all() and not active[-1][5]
    pos = io.read_run(out / "run.h5")["position"][-1, :scene.n_fluid]
    assert np.isnan(pos[5]).all() and np.isfinite(np.delete(pos, 5, 0)).all()
