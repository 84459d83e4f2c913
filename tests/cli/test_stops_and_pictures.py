"""What a user sees when a run goes wrong or is merely unusual: readable pictures of frames with
excluded particles, a stopped dam break's Martin & Moyce figure, advice that fits the reason of
a stop, and progress rates that leave out the frames that recompiled."""
import io
import json
import time
import warnings
from types import SimpleNamespace

import h5py
import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest

from sphjax import Phase, case, plot, rollout
from sphjax import io as sio
from sphjax_cli import main


@pytest.fixture
def figures(monkeypatch):
    """The figures sphjax.plot closes, kept open for the test to look at."""
    kept, close = [], plt.close
    monkeypatch.setattr(plot.plt, "close", kept.append)
    yield kept
    for fig in kept:
        close(fig)


def _run_with_an_excluded_particle(tmp_path):
    """run.h5 of the still tank (dp 0.05): frame 0 at rest, frame 1 with fluid particle 0
    excluded, parked 3h above the tank as step.py parks it, and a lifted gate-like outlier."""
    cfg = case.load("cases/still_tank.toml", ["dp=0.05", "t_end=0.1", "stop_after_excluded=0.1"])
    scene, particles, params = case.build(cfg)
    writer = sio.RunWriter(tmp_path / "run.h5", scene, particles, cfg, params, "test")
    active = np.ones(scene.n_total, bool)
    pos = particles.position.astype(np.float32)
    for k in range(2):
        if k:
            active[0] = False
            pos = pos.copy()
            pos[0] = (0.3, scene.tank[1] + 3 * scene.h)
        writer.write(SimpleNamespace(position=pos, velocity=np.zeros_like(pos) + 0.1 * k,
                                     density=particles.density, time=0.05 * k, active=active))
    writer.close()
    return sio.read_run(tmp_path / "run.h5"), scene


def _blank_columns(png) -> float:
    """The fraction of the image's columns that are white from top to bottom."""
    rgb = matplotlib.image.imread(png)[..., :3]
    return float(np.mean(np.all(rgb > 0.99, axis=(0, 2))))


def _check_particle_axes(fig, run, scene):
    """Every particle panel spans the tank (walls and dp around them), draws only finite,
    in-tank points, at a size of at least half a particle spacing across."""
    dp = scene.dp
    panels = [ax for ax in fig.axes if ax.collections and ax.get_aspect() == 1.0]
    assert panels
    for ax in panels:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert -3 * dp < x0 < 0 and scene.tank[0] < x1 < scene.tank[0] + 3 * dp, (x0, x1)
        assert -3 * dp < y0 < 0 and scene.tank[1] - dp < y1 < scene.tank[1] + 2 * dp, (y0, y1)
        width_pt = ax.get_window_extent().width * 72 / fig.dpi
        for c in ax.collections:
            xy = c.get_offsets()
            if not isinstance(c, matplotlib.collections.PathCollection) or not len(xy):
                continue
            assert np.all(np.isfinite(xy)) and np.all(xy[:, 1] < scene.tank[1] + dp)
            across = np.sqrt(c.get_sizes()[0])  # points
            assert across >= 0.5 * dp * width_pt / (x1 - x0), across


def test_snapshot_of_a_frame_with_an_excluded_particle_is_readable(tmp_path, figures):
    run, scene = _run_with_an_excluded_particle(tmp_path)
    (path,) = plot.snapshots(run, [0.05], tmp_path)
    _check_particle_axes(figures[-1], run, scene)
    drawn = sum(len(c.get_offsets()) for c in figures[-1].axes[0].collections)
    assert drawn == scene.n_total - 1  # the excluded particle is left out
    assert "1 excluded" in figures[-1].get_suptitle()  # and said so
    # the figure fits its panels: the old fixed 9 in width left over half of it blank
    assert _blank_columns(path) < 0.2, _blank_columns(path)
    # a file whose parked rows are not NaN (written by hand): /active alone leaves them out
    run["position"] = np.where(np.isnan(run["position"]), 3.0, run["position"])
    plot.snapshots(run, [0.05], tmp_path)
    _check_particle_axes(figures[-1], run, scene)


def test_vector_plot_leaves_excluded_particles_out(tmp_path, figures):
    run, scene = _run_with_an_excluded_particle(tmp_path)
    run["position"] = np.where(np.isnan(run["position"]), 3.0, run["position"])
    path = plot.vectors(run, 0.05, tmp_path)
    _check_particle_axes(figures[-1], run, scene)
    (ax,) = [a for a in figures[-1].axes if a.collections and a.get_aspect() == 1.0]
    quiver = [c for c in ax.collections if isinstance(c, matplotlib.quiver.Quiver)][0]
    assert np.all(quiver.get_offsets()[:, 1] < scene.tank[1])
    assert _blank_columns(path) < 0.2


def test_kinetic_energy_axis_spans_at_most_12_decades(tmp_path, figures):
    run, _ = _run_with_an_excluded_particle(tmp_path)  # E_k = 0 at t = 0
    plot.energy(run, tmp_path)
    low, high = figures[-1].axes[0].get_ylim()
    assert low >= 1e-12 * high / 4, (low, high)


def test_martin_moyce_of_a_stopped_run_says_the_error_is_not_available(tmp_path, figures):
    """A dam break that stopped after 0.04 s ends before any Table 2 or 6 point: no numpy
    warning, and the legend says why there is no error instead of "nan %"."""
    cfg = case.load("cases/dam_break.toml", ["dp=0.1", "t_end=0.04"])
    _, particles, _ = case.build(cfg)
    pos = np.stack([particles.position] * 3)
    run = dict(attrs=dict(n_fluid=int((particles.phase <= Phase.SEDIMENT).sum()), dp=0.1),
               time=np.array([0.0, 0.02, 0.04]), position=pos)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, err = plot.martin_moyce(run, tmp_path)
    labels = [t.get_text() for ax in figures[-1].axes for t in ax.get_legend().get_texts()]
    assert not any("nan" in s for s in labels), labels
    assert sum("error n/a: 0 point(s)" in s for s in labels) == 3, labels
    assert np.isnan(err["front"]) and np.isnan(err["height"])


def _scene(**kw):
    return SimpleNamespace(tank=(1.0, 0.5), dp=0.05, cfl=0.25, steps_per_frame=10, dt=1e-3,
                           n_fluid=100, stop_after_excluded=0.01, **kw)


def test_advice_of_a_stop_fits_its_reason():
    scene = _scene()
    particles = SimpleNamespace(phase=np.zeros(3, np.int8), rho0=np.full(3, 1000.0))
    # strict mode: out through the open top -> a taller tank; inside -> the time step
    top = rollout.describe_bad(scene, particles, 1, 7, 0.007, [0.6, 0.52, 3.0, 1000.0])
    assert "raise `tank.height` (now 0.5 m" in top and "lower `cfl`" not in top, top
    inside = rollout.describe_bad(scene, particles, 1, 7, 0.007, [0.6, 0.2, 30.0, 1600.0])
    assert "lower `cfl` (now 0.25)" in inside and "tank.height" not in inside, inside
    # through a side wall is no splash: the time step
    wall = rollout.describe_bad(scene, particles, 1, 7, 0.007, [1.2, 0.2, 30.0, 1000.0])
    assert "lower `cfl`" in wall and "tank.height" not in wall, wall
    # exclusions past stop_after_excluded: the advice of each reason, counted
    inf, nan = np.inf, np.nan
    ex = dict(time=np.array([0.004, 0.005, inf]), x=np.array([0.5, 0.6, nan]),
              y=np.array([0.51, 0.2, nan]), speed=np.array([3.0, 40.0, nan]),
              rho_ratio=np.array([1.0, 1.6, nan]))
    with pytest.raises(rollout.Unstable) as stop:
        rollout._record_exclusions(scene, SimpleNamespace(phase=np.zeros(3, np.int8)), ex, [],
                                   1, 4, None)
    assert "raise `tank.height` (now 0.5 m: the tank has no lid and 1 of the 2 left" in \
        str(stop.value) and "lower `cfl`" in str(stop.value), stop.value


def test_progress_rate_leaves_out_the_frames_that_recompiled():
    scene, stream = _scene(n_frames=10), io.StringIO()
    rate = rollout.Rate(scene)
    rate.add(1, 5.0)                    # compiled
    rate.add(2, 0.01)
    rate.add(3, 4.0, recompiled=True)   # a reallocation: the chunk redone and recompiled
    rate.add(4, 0.01)
    rollout.show_progress(scene, 4, rate, time.perf_counter(), stream)
    assert "1,000 steps/s  ETA 0 s" in stream.getvalue(), stream.getvalue()
    # and over recent frames: a dearer step after a larger list shows within a few frames
    for k in range(5, 11):
        rate.add(k, 0.1)
    assert rate.steps_per_s == pytest.approx(100.0)
    # only recompiled frames after the first: no rate yet, said so
    fresh = rollout.Rate(scene)
    fresh.add(2, 4.0, recompiled=True)
    rollout.show_progress(scene, 2, fresh, time.perf_counter(), stream)
    assert "recompiled after a reallocation" in stream.getvalue().split("\r")[-1]


OVERFLOW = ["--set", "dp=0.04", "--set", "t_end=0.06", "--set",
            "neighbors.capacity_multiplier=1.0"]


def test_a_run_that_reallocates_leaves_that_frame_out_of_its_rate(tmp_path, capsys, monkeypatch):
    seen = []
    add = rollout.Rate.add
    monkeypatch.setattr(rollout.Rate, "add", lambda self, k, s, **kw: (
        seen.append((k, kw.get("recompiled", False))), add(self, k, s, **kw))[1])
    assert main(["run", "dam_break", *OVERFLOW, "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    k = int(err.split("neighbour list overflow at frame ")[1].split(":")[0])
    assert (k, True) in seen and all(not r for f, r in seen if f != k), seen


def test_an_unstable_ensemble_stops_with_one_line_and_exit_3(tmp_path, capsys):
    out = tmp_path / "ens"
    with pytest.raises(SystemExit) as stop:
        main(["ensemble", "still_tank", "--vary", "alpha=0.02,0.05", "--set", "dp=0.05",
              "--set", "t_end=0.3", "--set", "cfl=5", "--quiet", "--out", str(out)])
    assert stop.value.code == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err)
    line = err[-1]
    assert line.startswith("error: member 0 (alpha = 0.02): unstable at step "), line
    assert " s): particle " in line and "lower `cfl` (now 5.0)" in line, line
    assert f"kept in {out / 'ensemble.h5'}" in line
    with h5py.File(out / "ensemble.h5") as f:
        assert f.attrs["status"].startswith("member 0 (alpha = 0.02): unstable at step")
        assert f["time"].shape[0] >= 1 and np.all(np.isfinite(f["position"][()]))
    assert not (out / "ensemble.json").exists()  # as summary.json: for a finished batch only


def test_ensemble_reports_overflow_and_progress_like_a_run(tmp_path, capsys):
    out = tmp_path / "ens"
    assert main(["ensemble", "dam_break", "--vary", "alpha=0.02,0.03", *OVERFLOW,
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    lines = [s.strip() for s in err.replace("\r", "\n").splitlines() if s.strip()]
    assert any(s.startswith("neighbour list overflow at frame") and "reallocated with capacity"
               in s for s in lines), err
    frames = [s for s in lines if s.startswith("t = ")]
    assert "compiling + first frame" in frames[0] and "2 members" in frames[0], frames
    assert all("steps/s  ETA" in s for s in frames[1:]) and len(frames) == 3, frames
    assert json.loads((out / "ensemble.json").read_text())["reallocations"] >= 1


def test_sphjax_plot_reads_back_an_override_with_a_space(tmp_path, capsys):
    """`--set plot.times='[0.05, 0.1]'` is one override: `sphjax plot` used to split it at the
    space and refuse the run's own config (error: --set '0.1]': expected key=value)."""
    assert main(["run", "cases/still_tank.toml", "--out", str(tmp_path), "--quiet", "--set",
                 "dp=0.05", "--set", "t_end=0.1", "--set", "plot.times=[0.05, 0.1]"]) == 0
    for png in tmp_path.glob("snapshot_*.png"):
        png.unlink()
    assert main(["plot", str(tmp_path)]) == 0, capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.glob("snapshot_*.png")) == [
        "snapshot_t0.050.png", "snapshot_t0.100.png"]
