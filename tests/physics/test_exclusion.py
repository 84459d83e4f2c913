"""A stray particle is excluded and the run goes on (issue 14): one particle of a still tank is
given a speed above c0 at t = 0; it is taken out at the first step, parked above the tank, and
the count, time and place are reported in summary.json and run.h5; the rest stays hydrostatic
and every observable ignores the parked particle."""
import dataclasses
import json

import h5py
import numpy as np

from sphjax import case, io, observe
from sphjax.cli import run_case

INJECTED = 7


def _with_bad_particle(particles, c0):
    vel = particles.velocity.copy()
    vel[INJECTED] = [0.0, -2.0 * c0]  # faster than c0: excluded at the first step
    return dataclasses.replace(particles, velocity=vel)


def _build_with(monkeypatch, change):
    """case.build patched: its particles go through change(particles, cfg)."""
    build = case.build

    def changed(c):
        scene, particles, params = build(c)
        return scene, change(particles, c), params

    monkeypatch.setattr(case, "build", changed)


def test_an_injected_bad_particle_is_excluded_and_the_run_completes(tmp_path, monkeypatch, capsys):
    cfg = case.load("still_tank", ["dp=0.05", "t_end=0.2", "output_interval=0.05"])
    _build_with(monkeypatch, lambda p, c: _with_bad_particle(p, c["c0"]))
    summary = run_case(cfg, tmp_path, progress=True)
    err = capsys.readouterr().err
    assert summary["excluded"] == 1
    (rec,) = json.loads((tmp_path / "summary.json").read_text())["exclusions"]
    assert rec["particle"] == INJECTED and rec["speed"] > cfg["c0"]
    assert 0.0 < rec["time"] <= 2 * summary["dt"]
    assert f"excluded particle {INJECTED} (water)" in err and "1 stray fluid particle" in err
    with h5py.File(tmp_path / "run.h5") as f:
        assert f.attrs["status"] == "complete"
        table = f["exclusions"][()]
        assert table.shape == (1, 6) and int(table[0, 0]) == INJECTED
        active = f["active"][()]
    assert active[0].all() and not active[-1][INJECTED] and active[-1].sum() == len(active[-1]) - 1
    run = io.read_run(tmp_path / "run.h5")
    nf = summary["n_fluid"]
    pos = run["position"][-1, :nf]
    assert np.isnan(pos[INJECTED]).all() and np.isfinite(np.delete(pos, INJECTED, 0)).all()
    # observables ignore it: the front is the wall side of the water, the others are in the tank
    assert np.isfinite(float(observe.front(pos, cfg["dp"])))
    assert float(observe.front(pos, cfg["dp"])) <= 0.5 + cfg["dp"]
    assert np.delete(pos, INJECTED, 0)[:, 1].max() < 0.5


def test_a_run_stopped_by_too_many_exclusions_keeps_them_in_run_h5(tmp_path, monkeypatch, capsys):
    """More than stop_after_excluded of the fluid lost: the run stops (exit 3) with its frames,
    and run.h5 /exclusions lists the particles taken out before it stopped."""
    import pytest

    cfg = case.load("still_tank", ["dp=0.05", "t_end=0.2", "output_interval=0.05",
                                   "stop_after_excluded=1e-6"])  # the first exclusion is one too many
    _build_with(monkeypatch, lambda p, c: _with_bad_particle(p, c["c0"]))
    with pytest.raises(SystemExit) as stop:
        run_case(cfg, tmp_path, progress=False)
    assert stop.value.code == 3
    assert "the 1 exclusion(s) (/exclusions) are kept" in capsys.readouterr().err
    with h5py.File(tmp_path / "run.h5") as f:
        assert f.attrs["status"].startswith("unstable at step")
        table = f["exclusions"][()]
        assert table.shape == (1, 6) and int(table[0, 0]) == INJECTED
        assert f["time"].shape[0] >= 1


def test_strict_mode_stops_a_particle_that_left_the_tank(tmp_path, monkeypatch, capsys):
    """stop_after_excluded = 0 (the rule of calibration and ensembles too): a particle outside
    the tank stops the run with its name and its place at the bad step, as a non-finite one
    does. Here it starts at rest 1 cm over the open top: it is flagged at the first step and
    falls back in before the chunk ends, so the message must come from that step."""
    import pytest

    cfg = case.load("still_tank", ["dp=0.05", "t_end=0.1", "stop_after_excluded=0"])
    top = cfg["tank.height"]

    def outside(particles, c):
        pos = particles.position.copy()
        pos[INJECTED] = [0.25, top + 0.01]  # over the top, at rest: only the tank test sees it
        return dataclasses.replace(particles, position=pos)

    _build_with(monkeypatch, outside)
    with pytest.raises(SystemExit) as stop:
        run_case(cfg, tmp_path, progress=False)
    assert stop.value.code == 3
    err = capsys.readouterr().err
    assert "unstable at step 1 " in err and f"particle {INJECTED} (water) at x = 0.25 m" in err
    y = float(err.split(" m, y = ")[1].split(" m ")[0])
    assert top < y <= top + 0.01  # where it was at step 1 (by the chunk's end it fell back in)
    assert "m has left the tank and has |v|" in err
