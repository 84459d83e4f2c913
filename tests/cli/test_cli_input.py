"""Bad command-line input ends in one line `error: ...` and exit code 2, before any work and with
no output left behind: argparse's own errors, an --out that cannot be a directory, a run.h5 that
is not a run's, --times outside the run, a malformed or repeated --vary. A run that cannot go on
(its neighbour list still overflows) stops in one line with exit code 3, its frames kept."""
import json
import re
import shutil

import h5py
import numpy as np
import pytest

from sphjax import case, rollout
from sphjax_cli import main

TINY = ["--set", "dp=0.05", "--set", "t_end=0.05", "--quiet"]  # still_tank: frames at 0, 0.05 s
ENSEMBLE = ["ensemble", "still_tank", "--vary", "alpha=0.01,0.02"]


def exit_code(argv):
    """`sphjax argv`'s exit code: main's return value or its SystemExit's."""
    try:
        return main(argv)
    except SystemExit as e:
        return e.code


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture
def no_build(monkeypatch):
    """A refusal comes before any work: building a case fails the test."""
    def build(cfg):
        raise AssertionError("the case was built: the input was not refused first")
    monkeypatch.setattr(case, "build", build)


@pytest.mark.parametrize("command", [["run", "still_tank"], ENSEMBLE], ids=["run", "ensemble"])
@pytest.mark.parametrize("out, message", [
    ("", "error: --out '': expected a directory name"),
    ("afile", "error: --out 'afile': 'afile' is a file, not a directory"),
    ("afile/sub", "error: --out 'afile/sub': 'afile' is a file, not a directory"),
    (None, "error: --out (default 'runs/still_tank"),  # runs/ is the file
], ids=["empty", "a file", "through a file", "default through a file"])
def test_an_out_that_is_empty_or_runs_through_a_file_is_refused(command, out, message, tmp_path,
                                                                 monkeypatch, capsys, no_build):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("a file, not a directory")
    (tmp_path / "runs").write_text("a file, not a directory")
    given = [] if out is None else ["--out", out]
    assert exit_code([*command, *TINY, *given]) == 2
    assert one_line(capsys).startswith(message)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "runs"]  # nothing made


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """run.h5 of a still_tank run with frames at t = 0, 0.05 and 0.1 s."""
    out = tmp_path_factory.mktemp("run")
    assert main(["run", "still_tank", *TINY, "--set", "t_end=0.1", "--out", str(out)]) == 0
    return out / "run.h5"


@pytest.fixture
def run_dir(finished_run, tmp_path):
    """A directory with a copy of the run's run.h5 alone (no pictures yet)."""
    shutil.copy(finished_run, tmp_path / "run.h5")
    return tmp_path


def _edit(path, change):
    with h5py.File(path, "a") as f:
        change(f)


def _no_frames(f):
    """As a run stopped while its first frame compiled: the datasets made, none written."""
    del f["active"]  # made at the first frame
    for name in ("time", "position", "velocity", "density", "pressure"):
        f[name].resize(0, axis=0)


BROKEN = {
    "empty": (lambda p: p.write_bytes(b""), "cannot be read as HDF5 (the file is empty)"),
    "random bytes": (lambda p: p.write_bytes(np.random.default_rng(0).bytes(4096)),
                     "cannot be read as HDF5 (file signature not found)"),
    "truncated": (lambda p: p.write_bytes(p.read_bytes()[:3000]),
                  "cannot be read as HDF5 (truncated file"),
    "no /pressure": (lambda p: _edit(p, lambda f: f.__delitem__("pressure")),
                     "no /pressure dataset"),
    "case not TOML": (lambda p: _edit(p, lambda f: f.attrs.__setitem__("case", "name = [oops")),
                      "the `case` attribute is not valid TOML"),
    "no frames": (lambda p: _edit(p, _no_frames), "no frames (/time is empty)"),
    # (one frame more than /time is a frame a kill cut off, left out: two more is no run's)
    "frames apart": (lambda p: _edit(p, lambda f: f["time"].resize(1, axis=0)),
                     "/position has shape (3, "),
}


@pytest.mark.parametrize("broken", BROKEN)
def test_plot_of_a_run_file_that_is_not_a_run_names_the_file_and_the_fault(broken, run_dir,
                                                                              capsys):
    spoil, fault = BROKEN[broken]
    spoil(run_dir / "run.h5")
    assert exit_code(["plot", str(run_dir)]) == 2
    assert one_line(capsys).startswith(f"error: {run_dir / 'run.h5'}: {fault}")
    assert not list(run_dir.glob("*.png"))


@pytest.mark.parametrize("t", ["-1", "nan", "inf", "0.2"])
def test_plot_times_outside_the_run_are_refused_with_its_span(t, run_dir, capsys):
    assert exit_code(["plot", str(run_dir), "--times", "0.05", t]) == 2
    assert one_line(capsys).startswith(f"error: --times {t}: expected times within the run's "
                                       f"3 frame(s), t = 0..0.1 s")
    assert not list(run_dir.glob("*.png"))  # not even the good time's snapshot


def test_plot_of_the_last_frame_is_still_drawn(run_dir):
    assert exit_code(["plot", str(run_dir), "--times", "0.1"]) == 0
    assert (run_dir / "snapshot_t0.100.png").exists()


@pytest.mark.parametrize("given, message", [
    (["--vary", "alpha=0.01:0.02:2:99"], "error: --vary 'alpha=0.01:0.02:2:99': expected a:b:n"),
    (["--vary", "alpha=log:0.01:0.02:2:99"],
     "error: --vary 'alpha=log:0.01:0.02:2:99': expected a:b:n"),
    (["--vary", "alpha=0.01,0.02", "--vary", "alpha=0.03,0.04"],
     "error: --vary alpha: given 2 times; give all its values in one"),
    (["--vary", "alpha=0.01,0.02", "--set", "alpha=0.5"],
     "error: --set alpha=0.5 and --vary alpha: both give alpha, and each member runs at its "
     "--vary value; drop one of them"),
    (["--vary", "wall.A=1,2", "--set", "wall={A=3}"],
     "error: --set wall={A=3} and --vary wall.A: both give wall.A"),
], ids=["a:b:n:extra", "log:a:b:n:extra", "twice", "also --set", "its table --set"])
def test_a_malformed_or_repeated_vary_is_refused(given, message, tmp_path, capsys, no_build):
    argv = ["ensemble", "still_tank", *TINY, "--out", str(tmp_path / "ens"), *given]
    assert exit_code(argv) == 2
    assert one_line(capsys).startswith(message)
    assert not (tmp_path / "ens").exists()


def test_a_vary_that_changes_the_scene_names_the_key_and_its_values(tmp_path, capsys):
    out = tmp_path / "ens"
    assert exit_code(["ensemble", "still_tank", *TINY, "--vary", "c0=35,40",
                      "--out", str(out)]) == 2
    message = one_line(capsys)
    assert message.startswith("error: --vary c0: c0 = 35 and c0 = 40 change the compiled scene "
                              "(dt = "), message
    assert not out.exists()


def test_an_ensemble_too_large_for_memory_is_refused_before_its_members_are_made(
        tmp_path, capsys, monkeypatch):
    """The old code made and validated a million configs (silent for minutes) before anything."""
    loads = []
    load = case.load
    monkeypatch.setattr(case, "load", lambda *a, **k: (loads.append(a), load(*a, **k))[1])
    assert exit_code(["ensemble", "still_tank", *TINY, "--vary", "eps_xsph=0.1:0.2:1000000",
                      "--out", str(tmp_path / "ens")]) == 2
    assert one_line(capsys).startswith("error: --vary: 1000000 members of ")
    assert len(loads) == 1 and not (tmp_path / "ens").exists()


def test_a_vary_that_turns_a_term_off_says_so(tmp_path, capsys):
    """The old message blamed the initial particles (identical here) and c0 / mu_max."""
    assert exit_code(["ensemble", "still_tank", *TINY, "--vary", "eps_xsph=0.0,0.5",
                      "--out", str(tmp_path / "ens")]) == 2
    assert one_line(capsys) == (
        "error: --vary eps_xsph: eps_xsph = 0 and eps_xsph = 0.5 change the compiled scene (the "
        "terms compiled differ: xsph False against True); vary only values that keep every term "
        "on or every member's off (a value of 0 leaves its term out): run such a member on its "
        "own")


@pytest.mark.parametrize("argv, message", [
    ([], "error: the following arguments are required: command; see sphjax --help"),
    (["--bogus"], "error: the following arguments are required: command; see sphjax --help"),
    (["run", "--bogus"], "error: unrecognized arguments: --bogus; see sphjax run --help"),
    (["run", "still_tank", "extra"], "error: unrecognized arguments: extra; see sphjax run --help"),
    (["calibrate", "still_tank", "--data", "obs.csv", "--iters", "abc"],
     "error: argument --iters: invalid int value: 'abc'; see sphjax calibrate --help"),
    (["calibrate", "still_tank", "--data", "obs.csv", "--method", "sgd"],
     "error: argument --method: invalid choice: 'sgd'"),
    (["calibrate", "still_tank"],
     "error: the following arguments are required: --data; see sphjax calibrate --help"),
    (["plot", "a_run", "--times", "abc"],
     "error: argument --times: invalid float value: 'abc'; see sphjax plot --help"),
    (["ensemble", "--num-processes", "two"],
     "error: argument --num-processes: invalid int value: 'two'; see sphjax ensemble --help"),
])
def test_argparse_errors_are_one_line_naming_the_help_to_read(argv, message, capsys):
    assert exit_code(argv) == 2
    err = one_line(capsys)
    assert err.startswith(message) and re.search(r"; see sphjax( \w+)? --help$", err), err


def test_a_run_of_one_frame_writes_no_rate_as_null(tmp_path, capsys):
    assert main(["run", "still_tank", *TINY, "--set", "output_interval=0.05",
                 "--out", str(tmp_path)]) == 0

    def strict(constant):
        raise AssertionError(f"summary.json holds {constant}: not strict JSON")

    summary = json.loads((tmp_path / "summary.json").read_text(), parse_constant=strict)
    assert summary["particle_steps_per_s"] is None
    line = next(s for s in capsys.readouterr().err.splitlines() if " steps in " in s)
    assert "the rate needs more than one frame" in line and "nan" not in line, line


OVERFLOW = ["--set", "dp=0.05", "--set", "t_end=0.1", "--set",
            "neighbors.capacity_multiplier=1.0", "--quiet"]  # the dam break outgrows its list


@pytest.mark.parametrize("command, h5, who", [
    (["run", "dam_break"], "run.h5", ""),
    (["ensemble", "dam_break", "--vary", "alpha=0.02,0.03"], "ensemble.h5",
     r"member \d \(alpha = 0\.0[23]\): "),
], ids=["run", "ensemble"])
def test_a_list_that_still_overflows_stops_in_one_line_with_exit_3(command, h5, who, tmp_path,
                                                                   monkeypatch, capsys):
    monkeypatch.setattr(rollout, "MAX_REALLOCATIONS", 0)  # the first overflow cannot be redone
    out = tmp_path / "o"
    assert exit_code([*command, *OVERFLOW, "--out", str(out)]) == 3
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    last = err.splitlines()[-1]
    stop = re.match(rf"error: {who}neighbour list still overflows at frame (\d+) \(t = [\d.]+ s\) "
                    r"after 0 reallocation\(s\), at capacity \d+", last)
    assert stop and last.endswith(f"kept in {out / h5}"), last
    with h5py.File(out / h5) as f:  # frames 0 .. k-1, before the frame that overflowed
        assert f["time"].shape[0] == int(stop.group(1))
        assert re.match(f"{who}neighbour list still overflows", f.attrs["status"])
