"""`python -m calibrate.twin` refuses bad flags up front: one line `error: ...`, exit code 2,
no simulation run and no file written."""
import os
import sys

import pytest

from calibrate import twin


@pytest.fixture
def no_simulation(monkeypatch, tmp_path):
    """A refusal must come before the synthetic observations or a fit are computed (the old
    code ran them first), and writes nothing into the working directory (tmp_path)."""
    def simulated(*args, **kwargs):
        raise AssertionError("a simulation was started")

    monkeypatch.setattr(twin, "synthetic", simulated)
    monkeypatch.setattr(twin, "Fit", simulated)
    monkeypatch.chdir(tmp_path)


def run_twin(argv, capsys, monkeypatch):
    """(exit code, stderr) of twin.main in-process, as `python -m calibrate.twin ARGV` runs it;
    argparse's refusals exit via SystemExit."""
    monkeypatch.setattr(sys, "argv", ["twin.py", *argv])
    try:
        rc = twin.main()
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--dp", "-1"], "--dp -1: expected a finite particle spacing > 0, m"),
    (["--dp", "nan"], "--dp nan: expected a finite particle spacing > 0, m"),
    (["--dp", "0.3"], "--dp 0.3 --t-end 0.3: the lab_gate case refuses them: dp = 0.3: too "
                      "coarse, blocks.0.height = 0.1 m holds 0 particle(s) across; need dp <= 0.05"),
    (["--t-end", "0.001"], "--t-end 0.001: expected a finite time >= 0.02 s (the first synthetic "
                           "observation; they are every 0.02 s)"),
    (["--truth", "abc", "--write", "x.csv"], "--truth 'abc': expected MU_B,TAU_B: two finite "
                                             "numbers > 0 (Pa s, Pa), e.g. --truth 1,20"),
    (["--truth", "1", "--write", "x.csv"], "--truth '1': expected MU_B,TAU_B: two finite "
                                           "numbers > 0 (Pa s, Pa), e.g. --truth 1,20"),
    (["--truth", "1,20"], "--truth '1,20': shapes the written observations; give it with "
                          "--write (the fits use TRUTH and the model's width)"),
    (["--method", "foo", "--dp", "0.05", "--t-end", "0.04"],
     "argument --method: invalid choice: 'foo' (choose from 'lm', 'adam'); see python -m "
     "calibrate.twin --help"),
    (["--write", "/dev/null/x.csv"], "--write '/dev/null/x.csv': '/dev/null' is not a folder; "
                                     "expected a file in one"),
    (["--write", "."], "--write '.': a directory; expected a file name (a CSV)"),
    (["--obs-width", "-1", "--write", "x.csv"], "--obs-width -1: expected a finite factor > 0 "
                                                "(the observable's width / the model's)"),
    (["--noise", "nan"], "--noise nan: expected a finite relative noise >= 0 (the observations "
                         "are scaled by 1 + noise N(0, 1))"),
    (["--iters", "-1"], "--iters -1: expected a whole number >= 0 (0: evaluate the start only)"),
])
def test_bad_flag_one_line_error_before_any_simulation(argv, message, no_simulation, tmp_path,
                                                       capsys, monkeypatch):
    rc, err = run_twin(argv, capsys, monkeypatch)
    assert (rc, err) == (2, f"error: {message}\n")
    assert os.listdir(tmp_path) == []


def test_good_flags_pass_the_checks(no_simulation):
    """The checks refuse only bad input: BENCHMARKS.md's --write command passes them."""
    args = twin.parser().parse_args(["--write", "runs/twin.csv", "--dp", "0.02", "--t-end", "0.3",
                                     "--truth", "0.3,30", "--obs-width", "1.5", "--noise", "0.01"])
    cfg, truth = twin.check_flags(args)
    assert (cfg["dp"], cfg["t_end"], cfg["sediment.mu_max"]) == (0.02, 0.3, twin.CAP)
    assert truth == {"sediment.mu_B": 0.3, "sediment.tau_B": 30.0}
