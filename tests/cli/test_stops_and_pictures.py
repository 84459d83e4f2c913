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


@pytest.mark.parametrize("command", [["run", "dam_break"],
                                     ["ensemble", "dam_break", "--vary", "alpha=0.02,0.03"]])
def test_an_overflow_is_reported_with_quiet_too(command, tmp_path, capsys):
    """--quiet leaves out the progress line, not the events: the old code printed an overflow
    (and an exclusion) only with the progress line."""
    assert main([*command, *OVERFLOW, "--quiet", "--out", str(tmp_path / "out")]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert any(s.startswith("neighbour list overflow at frame") and "reallocated with capacity"
               in s for s in lines), lines
    assert not any(s.startswith("t = ") for s in lines), lines  # still no progress line


def _still_run(cfg, times):
    """A run dict of `cfg`'s initial particles standing still at `times` (no simulation)."""
    _, particles, _ = case.build(cfg)
    f, n = len(times), len(particles.phase)
    return dict(attrs=dict(dp=cfg["dp"], n_fluid=int((particles.phase <= Phase.SEDIMENT).sum())),
                time=np.asarray(times, float), phase=particles.phase, mass=particles.mass,
                position=np.stack([particles.position] * f), velocity=np.zeros((f, n, 2)),
                density=np.stack([particles.density] * f), pressure=np.zeros((f, n)))


def test_a_stacked_snapshot_keeps_every_label_inside_the_figure(tmp_path, figures):
    """The dam break's 6 m x 3 m tank stacks its panels: constrained layout sized the margins
    before the equal aspect widened the panels, and cut `y (m)` off at the left edge."""
    run = _still_run(case.load("cases/dam_break.toml", ["dp=0.1", "t_end=0.04"]), [0.0])
    plot.snapshots(run, [0.0], tmp_path)
    fig = figures[-1]
    r = fig.canvas.get_renderer()
    labels = [ax.yaxis.label for ax in fig.axes if ax.get_ylabel() == "y (m)"]
    assert len(labels) == 3
    for artist in [*labels, *fig.axes]:
        box = artist.get_window_extent(r) if artist in labels else artist.get_tightbbox(r)
        assert 0 <= box.x0 and box.x1 <= fig.bbox.x1 and 0 <= box.y0 and box.y1 <= fig.bbox.y1, \
            (artist, box, fig.bbox)


def test_profile_times_after_the_run_are_drawn_once_as_its_last_frame(tmp_path, figures):
    """lab_gate with --set t_end=0.25: its profile times 0.32 and 0.52 s both drew the last
    frame under that frame's time, one curve on the other and the legend repeating."""
    cfg = case.load("cases/lab_gate.toml", ["dp=0.05", "t_end=0.04"])
    run = _still_run(cfg, [0.0, 0.02, 0.04])
    plot.sediment(run, cfg["observe.stations"], [0.02, 0.32, 0.52], tmp_path, h=case.h_of(cfg))
    ax = figures[-1].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(labels) == len(set(labels)) == 6, labels  # t = 0, 0.02 and the last frame
    assert "sediment, t = 0.04 s (last frame)" in labels, labels
    assert "profile times t = 0.32, 0.52 s are after the run's end" in ax.get_title()
    # the ensemble's summary: each time once, the same way
    path = tmp_path / "ensemble.h5"
    scene, particles, params = case.build(cfg)
    writer = sio.EnsembleWriter(path, scene, particles, cfg, ["gate.speed"], [[0.4], [0.6]],
                                [cfg["c0"]] * 2, "test")
    for t in run["time"]:
        writer.write(SimpleNamespace(**{k: np.stack([run[k][0]] * 2) for k in
                                        ("position", "velocity", "density")}, time=[t, t]))
    writer.close()
    figs = plot.ensemble_summary(path, cfg["observe.stations"], [0.32, 0.52], tmp_path,
                                 h=case.h_of(cfg))
    assert sorted(figs) == ["front_t0.04", "scour_x0.05_t0.04"], figs
    for ax in figures[-1].axes:
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["t = 0.04 s (last frame)"]
    assert "0.32, 0.52 s are after the run's end" in figures[-1].get_suptitle()


def test_vector_plot_has_a_key_of_a_round_speed(tmp_path, figures):
    run, _ = _run_with_an_excluded_particle(tmp_path)  # every particle at 0.1 m/s in frame 1
    plot.vectors(run, 0.05, tmp_path)
    (key,) = [a for ax in figures[-1].axes for a in ax.artists
              if isinstance(a, matplotlib.quiver.QuiverKey)]
    assert key.U == pytest.approx(0.1) and key.text.get_text() == "0.1 m/s"
    assert [plot.round_down(v) for v in (0.0, 0.0034, 1.9, 2.3, 7.0, 10.0)] == [
        1.0, 0.002, 1.0, 2.0, 5.0, 10.0]


STALE = ["run.h5", "sediment_profiles.png", "vectors_t0.200.png", "snapshot_t0.300.png",
         "probes.csv", "run.xdmf", "summary.json"]


def test_a_run_into_a_used_folder_clears_the_earlier_runs_files_only(tmp_path):
    """still_tank into a lab_gate run's folder left lab_gate's pictures beside its own."""
    for name in [*STALE, "notes.txt", "figure.png", "ensemble_members.png", "sediment_notes.png"]:
        (tmp_path / name).write_text("earlier")
    tiny = ["--set", "dp=0.05", "--set", "t_end=0.1", "--quiet", "--out", str(tmp_path)]
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", "still_tank", "--set", "dp=-1", *tiny[2:]]) == 2  # refused: untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert main(["run", "still_tank", *tiny]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ensemble_members.png", "figure.png", "kinetic_energy.png", "notes.txt",
                     "run.h5", "run.xdmf", "sediment_notes.png", "snapshot_t0.000.png",
                     "snapshot_t0.100.png", "summary.json"], names
    assert (tmp_path / "notes.txt").read_text() == "earlier"


def test_a_run_into_a_folder_without_an_earlier_run_removes_nothing(tmp_path):
    """A user's own folder (--out .): their probes.csv or summary.json is not sphjax's."""
    for name in ["probes.csv", "summary.json", "sediment_profiles.png"]:
        (tmp_path / name).write_text("mine")
    assert main(["run", "still_tank", "--set", "dp=0.05", "--set", "t_end=0.05", "--quiet",
                 "--out", str(tmp_path)]) == 0
    assert (tmp_path / "probes.csv").read_text() == "mine"
    assert (tmp_path / "sediment_profiles.png").read_text() == "mine"
    assert (tmp_path / "run.h5").is_file()


def test_an_ensemble_without_stations_pictures_its_members(tmp_path):
    """dam_break and still_tank have no observe.stations: their ensembles wrote no picture. An
    ensemble also clears the files of an earlier ensemble in its folder, and only those."""
    for name in ["ensemble.h5", "ensemble_summary.png", "ensemble_stations.png", "notes.txt",
                 "run.h5"]:
        (tmp_path / name).write_text("earlier")
    assert main(["ensemble", "still_tank", "--vary", "alpha=0.01,0.02", "--set", "dp=0.05",
                 "--set", "t_end=0.1", "--quiet", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ensemble.h5", "ensemble.json", "ensemble_members.png", "notes.txt",
                     "run.h5"], names
    assert matplotlib.image.imread(tmp_path / "ensemble_members.png").shape[1] > 600
