"""`sphjax calibrate` end to end on a user's CSV: a twin fit of the lab case (coarse), its
calibration.json, its pictures, and a landscape whose best grid point is the truth."""
import json

import numpy as np

from calibrate import observations
from calibrate.twin import CAP, TRUTH, synthetic
from sphjax import case
from sphjax_cli import main

SETS = ["dp=0.025", "t_end=0.08", f"sediment.mu_max={CAP}", 'precision="float32"']


def test_calibrate_writes_json_pictures_and_a_landscape_centred_on_the_truth(tmp_path, capsys):
    cfg = case.load("lab_gate", SETS)
    csv = tmp_path / "obs.csv"
    observations.save(synthetic(cfg, truth=TRUTH), csv, comment="twin of lab_gate")
    out = tmp_path / "fit"
    argv = ["calibrate", "lab_gate", "--data", str(csv), "--iters", "0", "--landscape", "3",
            "--landscape-factor", "2", "--out", str(out)]
    for k, v in TRUTH.items():        # start at the truth: the landscape is centred there
        argv += ["--set", f"{k}={v}"]
    for s in SETS:
        argv += ["--set", s]
    assert main(argv) == 0
    res = json.loads((out / "calibration.json").read_text())
    assert res["names"] == list(TRUTH) and res["initial"] == res["fitted"]
    np.testing.assert_allclose(res["fitted"], list(TRUTH.values()), rtol=1e-6)
    L = res["landscape"]
    np.testing.assert_allclose(L["values_0"], np.array([0.5, 1, 2]) * TRUTH["sediment.mu_B"], rtol=1e-6)
    err = np.array(L["error"], float)
    assert err.shape == (3, 3) and np.all(np.isfinite(err))
    # noise-free data from the truth: zero error at the centre (to float32 rounding), and every
    # other grid point, a factor 2 off in one parameter or both, misfits by far more
    assert err[1, 1] < 1e-5 and np.delete(err.ravel(), 4).min() > 30 * err[1, 1]
    for png in ("loss_history.png", "fit_vs_observed.png", "landscape.png"):
        assert (out / png).stat().st_size > 10_000, png
    lines = capsys.readouterr().err.splitlines()
    assert sum("landscape row" in s and "ETA" in s for s in lines) == 3


def test_bad_landscape_one_line_error(capsys, tmp_path):
    argv = ["calibrate", "rondon_loose", "--data", "rondon_loose", "--params", "sediment.tau_B",
            "--landscape", "4", "--out", str(tmp_path / "fit")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "error: --landscape 4: needs two or more --params (got 1: sediment.tau_B)"
    assert not (tmp_path / "fit").exists()


REFINED = ["dp=0.03", "t_end=0.04", f"sediment.mu_max={CAP}"]  # the refined fits' case


def twin_csv(tmp_path):
    """The lab case's twin observations (noise-free, every 0.01 s) at REFINED, as a CSV."""
    csv = tmp_path / "obs.csv"
    observations.save(synthetic(case.load("lab_gate", REFINED), truth=TRUTH, every=0.01), csv)
    return csv


def test_plain_command_with_global_start_and_refine_records_every_choice(tmp_path, capsys):
    """--start global on the first half of the curves (--horizon), LM there, then on all of
    them at a coarse dp, refined at the case's dp: calibration.json keeps the defaults it chose,
    the grid, every stage and the derivative of every iteration."""
    sets, csv = REFINED, twin_csv(tmp_path)
    out = tmp_path / "fit"
    argv = ["calibrate", "lab_gate", "--data", str(csv), "--start", "global", "--refine", "0.035",
            "--horizon", "0.02", "--iters", "1", "--jacobian", "fd", "--out", str(out)]
    for s in sets + [f"{k}={3 * v}" for k, v in TRUTH.items()]:
        argv += ["--set", s]
    assert main(argv) == 0
    res = json.loads((out / "calibration.json").read_text())
    assert res["defaults"][0] == "precision float32" and any("bounds" in d for d in res["defaults"])
    assert [s["dp"] for s in res["stages"]] == [0.035, 0.035, 0.03]
    assert [s["horizon"] for s in res["stages"]] == [0.02, None, None]
    n_obs = [s["observations"] for s in res["stages"]]
    assert 0 < n_obs[0] < n_obs[1] == n_obs[2] == len(observations.load(csv))
    g = res["global_start"]
    assert len(g["points"]) == 16 and g["error"] == np.nanmin(np.array(g["errors"], float))
    assert res["history"] and all(h["jacobian"]["used"] in ("ad", "fd", "broyden") and
                                  h["jacobian"]["reason"] for h in res["history"])
    assert res["identifiability"] and res["identifiability"][0].startswith("sediment.mu_B = ")
    err = capsys.readouterr().err
    assert "global start: best grid point" in err and "at dp 0.03 " in err


def test_auto_keeps_differences_after_a_coarse_check_chose_them(tmp_path, capsys, monkeypatch):
    """--jacobian auto over --refine: once the coarse stage's check finds the exact derivative
    unusable (forced here), the fine stage starts on differences without checking again, and
    says why; an exact Jacobian that agreed is checked again at the next stage."""
    from calibrate import cli, jacobian

    calls = []

    def disagree(*a, **k):
        calls.append(1)
        return dict(agree=False, reason="forced disagreement", columns=[])

    monkeypatch.setattr(jacobian, "compare", disagree)
    sets, csv = REFINED, twin_csv(tmp_path)
    out = tmp_path / "fit"
    argv = ["calibrate", "lab_gate", "--data", str(csv), "--refine", "0.035", "--iters", "1",
            "--out", str(out)]
    for s in sets + [f"{k}={3 * v}" for k, v in TRUTH.items()]:
        argv += ["--set", s]
    assert main(argv) == 0
    res = json.loads((out / "calibration.json").read_text())
    # the starts given with --set are where it starts: --start auto runs no grid then
    assert "global_start" not in res
    assert any(d.startswith("start at the values given with --set (sediment.mu_B, "
                            "sediment.tau_B") for d in res["defaults"]), res["defaults"]
    assert len(calls) == 1   # the coarse stage's check only
    assert [s["jacobian"] for s in res["stages"]] == ["auto", "fd"] and res["jacobian"] == "auto"
    first = res["history"][0]["jacobian"]   # the fine stage's first iteration
    assert first["used"] == "fd" and "check" not in first
    assert first["reason"] == "auto: the coarse dp 0.035 stage's check found forced disagreement"
    assert "jacobian fd (auto: the coarse dp 0.035 stage's check" in capsys.readouterr().err
    # an exact Jacobian that agreed: the next stage is auto again
    agreed = dict(history=[dict(jacobian=dict(used="ad", reason="agree", check=[]))])
    assert cli.next_jacobian("auto", None, agreed, "coarse") == ("auto", None)
    assert cli.next_jacobian("ad", None, res, "coarse") == ("ad", None)


def test_start_auto_chooses_the_grid_unless_a_start_is_given():
    from calibrate.defaults import GRID_MAX, start_for

    two = ["sediment.mu_B", "sediment.tau_B"]
    assert start_for(two, ["dp=0.02"])[0] == "global"
    mode, note = start_for(two, ["dp=0.02", " sediment.tau_B = 90"])
    assert mode == "case" and "(sediment.tau_B;" in note
    many = [f"p{i}" for i in range(GRID_MAX + 1)]
    mode, note = start_for(many, [])
    assert mode == "case" and f"more than {GRID_MAX} parameters" in note
    assert start_for(many[:GRID_MAX], [])[0] == "global"


def test_the_plain_command_starts_from_the_grid(tmp_path):
    """No start given for the fitted parameters: --start auto (the default) evaluates the coarse
    grid and starts LM from its best point, and says so in its defaults. Into the folder of an
    earlier fit with a landscape: that fit's files are cleared, a user's own file is kept."""
    csv, out = twin_csv(tmp_path), tmp_path / "fit"
    out.mkdir()
    for name in ("calibration.json", "landscape.png", "notes.txt"):
        (out / name).write_text("earlier")
    argv = ["calibrate", "lab_gate", "--data", str(csv), "--iters", "0", "--refine", "none",
            "--out", str(out)]
    for s in REFINED:
        argv += ["--set", s]
    assert main(argv) == 0
    res = json.loads((out / "calibration.json").read_text())
    g = res["global_start"]
    assert len(g["points"]) == 16
    np.testing.assert_allclose(res["initial"], g["best"], rtol=1e-6)
    assert any(d.startswith("start at the best point of a coarse grid") for d in res["defaults"])
    assert not any("--start global" in line for line in res["identifiability"])
    assert not (out / "landscape.png").exists() and (out / "notes.txt").read_text() == "earlier"


def test_a_fit_that_goes_unstable_names_the_point_step_time_and_particle(tmp_path, capsys):
    """As a run that stops: one line naming where, exit code 3 (the old message, "the rollout
    went unstable during the ...: narrow the bounds", named none of it, with exit code 2, and
    its advice could not help a fit of --iters 0)."""
    csv = tmp_path / "obs.csv"
    csv.write_text("quantity,t,x,value\nsediment_front,0.1,,0.21\nsediment_front,0.2,,0.22\n")
    argv = ["calibrate", "birnbaum", "--set", "dp=0.04", "--set", "t_end=0.3", "--set",
            "output_interval=0.05", "--set", "cfl=5", "--refine", "none", "--iters", "1",
            "--jacobian", "fd", "--start", "case", "--params", "sediment.K", "--data", str(csv),
            "--out", str(tmp_path / "fit")]
    assert main(argv) == 3
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("error: the rollout at sediment.K = 10 went unstable during the "
                           "finite-difference Jacobian: unstable at step "), line
    assert " s): particle " in line and "if the fit stepped there, narrow its --bounds" in line
    assert not (tmp_path / "fit" / "calibration.json").exists()
