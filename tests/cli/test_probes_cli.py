"""`sphjax run` of a case with [[probes]]: /probes in run.h5, probes.csv, probes.png."""
import h5py
import numpy as np

from sphjax import case, checks
from sphjax_cli import main


def test_lobovsky_case_validates_without_warnings():
    cfg = case.load("dam_break_lobovsky")
    assert checks.warnings(cfg) == []
    assert [p["name"] for p in cfg["probes"]] == ["H1", "H2", "H3", "H4", "P1", "P2", "P1_point"]
    assert [p["radius"] for p in cfg["probes"][4:]] == [0.08, 0.08, None]
    assert [p["smoothing"] for p in cfg["probes"][4:]] == [None, None, 1.0]
    scene, _, _ = case.build(cfg)
    assert scene.n_fluid == 60 * 30


def test_lobovsky_two_frames_write_probes(tmp_path, capsys):
    """Two frames at dp 0.05, probes every 2nd step: the datasets are documented, H1 (in the
    column) reads about H = 0.3 m at the start and the gauges beyond the front read 0."""
    assert main(["run", "dam_break_lobovsky", "--out", str(tmp_path), "--quiet", "--set", "dp=0.05",
                 "--set", "t_end=0.04", "--set", "probe_interval=0.002",
                 "--set", "dt_margin=1.0"]) == 0
    with h5py.File(tmp_path / "run.h5") as f:
        g = f["probes"]
        dt = f.attrs["dt"]
        assert g.attrs["every_steps"] == 2 and np.isclose(g.attrs["interval"], 2 * dt)
        t = g["time"][()]
        n_steps = round(0.04 / dt)
        assert len(t) == n_steps // 2 + 1 and t[0] == 0 and np.isclose(t[-1], n_steps * dt)
        assert g["H1"].shape == t.shape and g["H1"].attrs["units"] == "m"
        assert g["P1"].attrs["units"] == "Pa" and g["P1"].attrs["kind"] == "pressure"
        assert np.isclose(g["P1"].attrs["y"], 0.003) and g["P1"].attrs["radius"] == 0.08
        assert abs(g["H1"][0] - 0.3) < 0.01 and np.all(g["H4"][()] == 0)
    lines = (tmp_path / "probes.csv").read_text().splitlines()
    assert lines[0].startswith("# units: time s, H1 m") and lines[1] == "time,H1,H2,H3,H4,P1,P2,P1_point"
    assert len(lines) == len(t) + 2
    assert (tmp_path / "probes.png").stat().st_size > 0


def test_velocity_probe_columns(tmp_path):
    """A velocity probe is one (T, 2) dataset and two CSV columns name_u, name_v (written from
    made-up samples: no run needed)."""
    from sphjax import io

    src = case.load("still_tank")["_text"]
    path = tmp_path / "tank.toml"
    path.write_text(src + '\n[[probes]]\nname = "v"\nkind = "velocity"\nx = 0.25\ny = 0.25\n'
                    '\n[[probes]]\nname = "L"\nkind = "water_level"\nx = 0.25\n')
    cfg = case.load(path, ["dp=0.05"])
    scene, particles, params = case.build(cfg)
    w = io.RunWriter(tmp_path / "run.h5", scene, particles, cfg, params, "test")
    w.write_probes(np.array([0.0, 0.1]), {"v": np.array([[1.0, 2.0], [3.0, 4.0]]),
                                          "L": np.array([0.5, 0.49])})
    w.write_probes(np.array([0.2]), {"v": np.array([[5.0, 6.0]]), "L": np.array([0.48])})
    w.close()
    run = io.read_run(tmp_path / "run.h5")
    assert run["probes"]["names"] == ["v", "L"] and run["probes"]["series"]["v"].shape == (3, 2)
    io.write_probes_csv(run, tmp_path / "probes.csv")
    lines = (tmp_path / "probes.csv").read_text().splitlines()
    assert lines[0] == "# units: time s, v_u m/s, v_v m/s, L m"
    assert lines[1] == "time,v_u,v_v,L" and lines[4] == "0.2,5,6,0.48"
