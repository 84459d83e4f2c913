"""`sphjax calibrate` refuses bad --bounds with one line naming the key and value, writing nothing."""
import pytest

from sphjax_cli import main


@pytest.mark.parametrize("bounds, message", [
    ("sediment.K=1:2", "error: --bounds 'sediment.K=1:2': 'sediment.K' is not a fitted parameter "
                       "(--params sediment.mu_B,sediment.tau_B)"),
    ("sediment.tau_B=5:1", "error: --bounds 'sediment.tau_B=5:1': expected KEY=LO:HI with 0 < LO < HI"),
    ("sediment.tau_B=x", "error: --bounds 'sediment.tau_B=x': expected KEY=LO:HI with 0 < LO < HI"),
])
def test_bad_bounds_one_line_error(bounds, message, capsys, tmp_path):
    out = tmp_path / "fit"
    argv = ["calibrate", "rondon_loose", "--data", "rondon_loose", "--bounds", bounds,
            "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == message and not any("Traceback" in e for e in err)
    assert not out.exists()


@pytest.mark.parametrize("extra, message", [
    (["--params", ","], "error: --params: expected one or more of alpha, beta"),
    (["--params", "beta"], "error: --params beta: its case value 0 must be > 0 for a log-space "
                           "fit (start it with --set beta=...)"),
    (["--landscape", "1"], "error: --landscape 1: expected 0 (none) or a grid of N >= 2"),
    (["--landscape-factor", "1"], "error: --landscape-factor 1: expected a factor > 1"),
    (["--horizon", "1.5,0.5"], "error: --horizon '1.5,0.5': expected increasing times in s, each "
                               "> 0 and before the last observation (t = 2 s)"),
    (["--refine", "fine"], "error: --refine 'fine': expected a coarse particle spacing dp > 0, "
                           "'auto' or 'none'"),
    (["--horizon", "3"], "error: --horizon '3': expected increasing times in s, each > 0 and "
                         "before the last observation (t = 2 s)"),
])
def test_bad_params_and_landscape_one_line_error(extra, message, capsys, tmp_path):
    out = tmp_path / "fit"
    argv = ["calibrate", "rondon_loose", "--data", "rondon_loose", "--out", str(out)] + extra
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(message) and not any("Traceback" in e for e in err), err
    assert not out.exists()
