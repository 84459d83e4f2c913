"""`probe:<column>` observations: accepted when the case has that probe, a one-line error when
not, and predicted by the forward model from the probe's reading."""
import tomllib
from importlib import resources

import numpy as np
import pytest

from calibrate import observations
from sphjax import case
from sphjax.case import CaseError
from sphjax_cli import main

CSV = """quantity,t,x,value
probe:H1,0.10,,0.29
probe:P1,0.50,,900.0
water_front,0.40,,0.9
"""
LOBOVSKY = ["H1", "H2", "H3", "H4", "P1", "P2"]


def test_probe_rows_are_accepted(tmp_path):
    p = tmp_path / "obs.csv"
    p.write_text(CSV)
    obs = observations.load(p, t_end=1.5, probes=LOBOVSKY)
    assert obs.quantity[:2] == ("probe:H1", "probe:P1") and np.isnan(obs.x[0])


@pytest.mark.parametrize("row, message", [
    ("probe:H9,0.1,,0.3", "line 2, quantity = 'probe:H9': no probe 'H9' in the case (its probes: "
                          "H1, H2, H3, H4, P1, P2)"),
    ("probe:H1,0.1,0.3,0.3", "line 2, x = '0.3': must be empty for probe:H1"),
])
def test_bad_probe_rows_one_line_error(tmp_path, row, message):
    p = tmp_path / "bad.csv"
    p.write_text("quantity,t,x,value\n" + row + "\n")
    with pytest.raises(CaseError) as e:
        observations.load(p, t_end=1.5, probes=LOBOVSKY)
    assert message in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_calibrate_cli_names_the_unknown_probe(tmp_path, capsys):
    p = tmp_path / "obs.csv"
    p.write_text("quantity,t,x,value\nprobe:gauge3,0.1,,0.3\n")
    assert main(["calibrate", "dam_break_lobovsky", "--data", str(p), "--params", "alpha",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"error: {p}: line 2, quantity = 'probe:gauge3': no probe 'gauge3'")


def test_forward_model_predicts_probe_observations():
    """A still tank's level gauge and pressure sensor as observations: the model predicts the
    depth (2 %) and rho g (H - y) (5 %: the still tank's own pressure swing, tests/unit)."""
    from calibrate.model import ForwardModel
    from sphjax.probes import make_probes

    raw = tomllib.loads(resources.files("sphjax").joinpath("cases", "still_tank.toml").read_text())
    raw["probes"] = [dict(name="L", kind="water_level", x=0.25),
                     dict(name="P", kind="pressure", x=0.25, y=0.1)]
    # the paper's scheme, as when the 5 % was measured (the shipped Fourtakas + Verlet: 5.03 %)
    cfg = case.validate(case.apply_overrides(raw, ["dp=0.05", "t_end=0.1", "output_interval=0.05",
                                                   'integrator="predictor_corrector"',
                                                   'physics.density_diffusion="none"']))
    scene, particles, params = case.build(cfg)
    obs = observations.Observations(("probe:L", "probe:P", "probe:L"), np.array([0.0, 0.05, 0.1]),
                                    np.full(3, np.nan), np.zeros(3), np.ones(3))
    model = ForwardModel(scene, particles, obs, probe_specs=cfg["probes"],
                         probe_sample=make_probes(cfg, particles))
    pred, aux = model.forward(params)
    pred = np.asarray(pred)
    assert not bool(aux["overflow"]) and not bool(aux["unstable"])
    assert abs(pred[0] - 0.5) < 0.01 and abs(pred[2] - 0.5) < 0.01, pred
    assert abs(pred[1] / (1000 * 9.81 * 0.4) - 1) < 0.05, pred
    with pytest.raises(CaseError, match=r"^quantity 'probe:Q': no probe 'Q' in the case \(its "
                                        r"probes: L, P\)$"):
        ForwardModel(scene, particles, observations.Observations(
            ("probe:Q",), np.array([0.1]), np.array([np.nan]), np.zeros(1), np.ones(1)),
            probe_specs=cfg["probes"], probe_sample=make_probes(cfg, particles))
