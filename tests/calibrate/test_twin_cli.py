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


def test_twin_fits_write_their_json_and_each_fits_pictures(tmp_path, capsys, monkeypatch):
    """The fits (their rollouts stubbed: what is tested is what they write) go to --out:
    twin.json with one row per start, and each start's calibration.json, loss_history.png and
    fit_vs_observed.png; an earlier fit's landscape.png in a start's folder is cleared."""
    import json

    import numpy as np

    from calibrate.observations import Observations

    obs = Observations(("sediment_height",) * 2, np.array([0.02, 0.04]), np.array([0.05, 0.05]),
                       np.array([0.1, 0.099]), np.ones(2))

    class Fitted:
        traces = 1

        def __init__(self, cfg, observed, names, bounds):
            self.names = names

        def run(self, method, iters, p_init, log):
            p = [float(v) for v in p_init]
            return dict(method=method, names=self.names, initial=p, fitted=p, error=0.01,
                        history=[dict(iter=0, error=0.01, grad_norm=0.1)], wall_s=0.0,
                        standard_errors=[1.0, 1.0], correlation=[[1.0, -0.5], [-0.5, 1.0]],
                        predictions=[0.1, 0.098])

    monkeypatch.setattr(twin, "synthetic", lambda cfg, noise: obs)
    monkeypatch.setattr(twin, "Fit", Fitted)
    out = tmp_path / "twin"
    (out / "start_3x").mkdir(parents=True)
    for name in ("calibration.json", "landscape.png"):
        (out / "start_3x" / name).write_text("earlier")
    rc, err = run_twin(["--dp", "0.05", "--t-end", "0.04", "--out", str(out)], capsys, monkeypatch)
    assert (rc, err) == (0, "")
    res = json.loads((out / "twin.json").read_text())
    assert [f["start"] for f in res["fits"]] == list(twin.STARTS)
    np.testing.assert_allclose(res["fits"][0]["rel_error"], [2.0, 2.0], rtol=1e-12)
    for folder in ("start_3x", "start_0.333x"):
        for png in ("loss_history.png", "fit_vs_observed.png"):
            assert (out / folder / png).stat().st_size > 10_000, (folder, png)
        start = json.loads((out / folder / "calibration.json").read_text())["initial"]
        np.testing.assert_allclose(start, np.array(list(twin.TRUTH.values())) * float(folder[6:-1]),
                                   rtol=2e-3)  # 0.333 for 1/3
    assert not (out / "start_3x" / "landscape.png").exists()


def test_write_and_out_together_are_refused(no_simulation, tmp_path, capsys, monkeypatch):
    rc, err = run_twin(["--write", "x.csv", "--out", "fits"], capsys, monkeypatch)
    assert (rc, err) == (2, "error: --out 'fits': names the fits' folder; --write makes no fit "
                            "(give one of them)\n")
    assert os.listdir(tmp_path) == []
