"""`sphjax calibrate` refuses bad flags, parameters and observation files up front: one line
`error: ...`, exit code 2, no fit started and no output folder made."""
import pytest

import calibrate.fit
from sphjax_cli import main

GOOD = "quantity,t,x,value\nsediment_front,0.1,,0.21\nsediment_front,0.2,,0.22\n"


@pytest.fixture
def no_fit(monkeypatch):
    """A refusal must come before any fit is set up (the old code built one, then failed)."""
    def started(*args, **kwargs):
        raise AssertionError("a fit was started")

    monkeypatch.setattr(calibrate.fit.Fit, "__init__", started)


def calibrate_argv(tmp_path, extra, data=GOOD, case="birnbaum", params="sediment.K"):
    """The audit's small Birnbaum fit with `extra` flags (later flags win), its CSV in tmp_path."""
    csv = tmp_path / "obs.csv"
    if isinstance(data, bytes):
        csv.write_bytes(data)
    else:
        csv.write_text(data)
    return (["calibrate", case, "--set", "dp=0.04", "--set", "t_end=0.3", "--set",
             "output_interval=0.05", "--refine", "none", "--iters", "1", "--jacobian", "fd",
             "--params", params, "--data", str(csv), "--out", str(tmp_path / "fit")] + extra)


def refused(argv, capsys, tmp_path):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert not (tmp_path / "fit").exists()
    return err[0]


@pytest.mark.parametrize("extra, message", [
    (["--window", "nan"], "error: --window nan: expected a finite time > 0"),
    (["--window", "inf"], "error: --window inf: expected a finite time > 0"),
    (["--window", "-1"], "error: --window -1: expected a finite time > 0"),
    (["--iters", "-3"], "error: --iters -3: expected a whole number >= 0"),
    (["--method", "adam", "--lr", "-0.5"], "error: --lr -0.5: expected a finite step > 0"),
    (["--method", "adam", "--lr", "nan"], "error: --lr nan: expected a finite step > 0"),
    (["--landscape-factor", "inf"], "error: --landscape-factor inf: expected a factor > 1"),
    (["--bounds", "sediment.K=1e-3:inf"],
     "error: --bounds 'sediment.K=1e-3:inf': HI = inf: expected a finite upper bound"),
    (["--set", "sediment.mu_max=1e7"], "error: sediment.mu_max = 1e+07: the viscous limit"),
    (["--refine", "1"], "error: --refine 1: the coarse stage is refused: dp = 1.0: too coarse"),
    (["--refine", "inf"], "error: --refine 'inf': expected a coarse particle spacing dp > 0"),
    (["--refine", "0.002"], "error: --refine 0.002: not coarser than the case's dp = 0.04"),
    (["--bounds", "sediment.K=1:2", "--bounds", "sediment.K=3:4"],
     "error: --bounds 'sediment.K=3:4': sediment.K is given twice (--bounds sediment.K=1:2 "
     "before)"),
])
def test_bad_flags_are_refused_before_any_fit_or_folder(extra, message, capsys, tmp_path,
                                                        no_fit):
    line = refused(calibrate_argv(tmp_path, extra), capsys, tmp_path)
    assert line.startswith(message), line


@pytest.mark.parametrize("case, params, message", [
    ("birnbaum", "gate.speed", "error: --params gate.speed: has no effect on the case "
                               "'birnbaum': it has no [gate]"),
    ("still_tank", "sediment.mu_B", "error: --params sediment.mu_B: has no effect on the case "
                                    "'still_tank': it has no sediment block"),
    ("birnbaum", "sediment.mu_B", "error: --params sediment.mu_B: has no effect on the case "
                                  "'birnbaum': sediment.law = 'hbp' reads sediment.K"),
    ("birnbaum", "sediment.K,sediment.K", "error: --params sediment.K,sediment.K: sediment.K is "
                                          "given twice"),
])
def test_a_parameter_the_case_lacks_or_never_reads_is_refused(case, params, message, capsys,
                                                               tmp_path, no_fit):
    data = GOOD if case == "birnbaum" else "quantity,t,x,value\nwater_front,0.05,,0.5\n"
    argv = calibrate_argv(tmp_path, ["--set", "t_end=0.05"] if case == "still_tank" else [],
                          data=data, case=case, params=params)
    line = refused(argv, capsys, tmp_path)
    assert line.startswith(message), line


@pytest.mark.parametrize("rows, message", [
    ("sediment_height,0.1,5.0,0.05\n", "line 2, x = 5: outside the tank (0..0.8 m)"),
    ("sediment_front,0.1,,0.22,1,extra\n",
     "line 2, cells = 6: expected at most 4 (quantity,t,x,value)"),
    ("sediment_front,0.1,,0.22\nsediment_front,0.1,,0.30\n",
     "line 3, value = 0.3: line 2 gives sediment_front at t = 0.1 s the value 0.22"),
    # the old code fitted a prediction of 0 throughout
    ("sediment_front,0.1,,0.22\nwater_front,0.2,,0.5\n",
     "line 3, quantity = 'water_front': the case has no water block (its blocks: sediment)"),
])
def test_bad_observation_rows_are_refused_with_file_and_line(rows, message, capsys, tmp_path,
                                                              no_fit):
    argv = calibrate_argv(tmp_path, [], data="quantity,t,x,value\n" + rows)
    line = refused(argv, capsys, tmp_path)
    assert line == f"error: {tmp_path / 'obs.csv'}: {message}" or line.startswith(
        f"error: {tmp_path / 'obs.csv'}: {message};"), line


def test_a_zero_value_is_refused_by_eq26_and_kept_by_lsq(capsys, tmp_path, no_fit):
    """eq. 26 divides by the observed value: the old code silently took a zero's residual in
    metres among the relative ones."""
    data = "quantity,t,x,value\nsediment_height,0.1,0.3,0.0\nsediment_front,0.2,,0.22\n"
    line = refused(calibrate_argv(tmp_path, [], data=data), capsys, tmp_path)
    assert line == (f"error: {tmp_path / 'obs.csv'}: line 2, value = 0: eq. 26 (--loss eq26, "
                    f"the default) divides by the observed value; fit with --loss lsq, or leave "
                    f"it out"), line
    with pytest.raises(AssertionError, match="a fit was started"):  # lsq: no refusal
        main(calibrate_argv(tmp_path, ["--loss", "lsq"], data=data))


def test_a_data_set_the_case_cannot_predict_is_refused(capsys, tmp_path, no_fit):
    argv = calibrate_argv(tmp_path, ["--data", "birnbaum", "--set", "t_end=0.3"], case="dam_break",
                          params="alpha")
    line = refused(argv, capsys, tmp_path)
    assert line == ("error: --data birnbaum: its sediment_front observations cannot be fitted: "
                    "the case has no sediment block (its blocks: water)"), line


def test_a_start_outside_the_bounds_is_noted(capsys, tmp_path, no_fit):
    """The old code moved the start onto the bound without a word."""
    argv = calibrate_argv(tmp_path, ["--start", "case", "--bounds", "sediment.K=100:200"])
    with pytest.raises(AssertionError, match="a fit was started"):
        main(argv)
    err = capsys.readouterr().err
    assert "note: sediment.K's start " in err and "lies outside its bounds 100..200: the fit " \
        "starts from 100" in err, err


def test_a_parameter_without_default_bounds_starts_from_the_case_without_a_note(
        capsys, tmp_path, no_fit):
    """The note's first version looked up bounds every fitted name has not (a KeyError
    traceback for `--params alpha --set alpha=0.03`)."""
    argv = calibrate_argv(tmp_path, ["--set", "alpha=0.03", "--set", "t_end=0.05"],
                          data="quantity,t,x,value\nwater_front,0.05,,0.5\n", case="dam_break",
                          params="alpha")
    with pytest.raises(AssertionError, match="a fit was started"):
        main(argv)
    assert "lies outside its bounds" not in capsys.readouterr().err


def test_the_same_value_twice_is_kept(tmp_path):
    from calibrate import observations

    path = tmp_path / "obs.csv"
    path.write_text("quantity,t,x,value\nsediment_front,0.1,,0.22\nsediment_front,0.1,,0.22\n")
    assert len(observations.load(path)) == 2


def test_an_observation_file_that_is_not_utf8_is_refused(capsys, tmp_path, no_fit):
    argv = calibrate_argv(tmp_path, [], data=b"\xff\xfe" + GOOD.encode("utf-16-le"))
    line = refused(argv, capsys, tmp_path)
    assert line == (f"error: {tmp_path / 'obs.csv'}: byte 0xff at offset 0 is not UTF-8: an "
                    f"observation CSV must be UTF-8 text")


def test_an_empty_out_is_refused(capsys, tmp_path, monkeypatch, no_fit):
    monkeypatch.chdir(tmp_path)   # the old code wrote to runs/<name>_calibration instead
    line = refused(calibrate_argv(tmp_path, ["--out", ""]), capsys, tmp_path)
    assert line == "error: --out '': expected a directory name"
    assert not (tmp_path / "runs").exists()


def test_an_out_below_a_file_is_refused(capsys, tmp_path, no_fit):
    (tmp_path / "afile").write_text("")
    line = refused(calibrate_argv(tmp_path, ["--out", str(tmp_path / "afile" / "sub")]), capsys,
                   tmp_path)
    assert line.startswith(f"error: --out '{tmp_path / 'afile' / 'sub'}': '{tmp_path / 'afile'}' "
                           f"is a file, not a directory")
