"""Pictures (matplotlib, Agg): particle snapshots and the comparison with reference data."""
from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import data, observe  # noqa: E402
from .state import Phase  # noqa: E402

PHASE_COLORS = {Phase.WATER: "tab:blue", Phase.SEDIMENT: "tab:brown", Phase.WALL: "0.3",
                Phase.GATE: "tab:red"}


def _save(fig, path, dpi: int = 120) -> Path:
    """Write a figure and free it."""
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def per_frame(reading, *frames, **fixed):
    """reading(*one_frame, **fixed) of every frame (frames: arrays with the frame first), as one
    compiled, vmapped call: a reading called frame by frame dispatches each of its operations
    per frame (the lab case's 31 frames of sediment heights: 1.10 s so, 0.10 s
    vmapped)."""
    import jax

    return np.asarray(jax.jit(jax.vmap(lambda *f: reading(*f, **fixed)))(*frames))


def _frame_at(run, t):
    return int(np.argmin(np.abs(run["time"] - t)))


def profile_frames(time, times):
    """{frame: legend label} of the profile times, each frame once, and a note naming the times
    after the run's last frame (a case's own when --set t_end shortened the run, or a stopped
    run): those are drawn once, as the last frame marked so (each was drawn as that frame, under
    the frame's time, one curve on another and the legend repeating)."""
    late = [t for t in times if t > time[-1] + 1e-6]
    frames = {}
    for t in times:
        k = _frame_at({"time": time}, t)
        frames[k] = f"t = {time[k]:.2f} s" + (" (last frame)" if t in late else "")
    note = f"profile times t = {', '.join(f'{t:g}' for t in late)} s are after the run's end"
    note = note if late else ""
    return frames, note


def shown(run, k):
    """(N,) bool: the particles of frame k to draw, those not excluded (run.h5 `/active`, whose
    excluded rows io.read_run reads at NaN positions; a file written by hand may park them)."""
    ok = np.isfinite(run["position"][k]).all(-1)
    if "active" in run:
        ok &= run["active"][k] != 0
    return ok


def tank_box(run):
    """(x0, x1, y0, y1), m: the wall rows at t = 0 and dp around them, the limits of every
    picture of the particles, so that neither an excluded particle parked 3h above the tank nor
    a gate lifted out of it squeezes the tank into a corner."""
    dp = float(run["attrs"]["dp"])
    pos = run["position"][0]
    ok = shown(run, 0)
    wall = ok & (run["phase"] == Phase.WALL)
    pts = pos[wall] if wall.any() else pos[ok]
    (x0, y0), (x1, y1) = pts.min(0) - dp, pts.max(0) + dp
    return float(x0), float(x1), float(y0), float(y1)


def _layout(box, n: int):
    """(rows, cols), figure size and panel width (in) for n equal-aspect panels of the tank box:
    side by side for a tank about as high as long, stacked for a flatter one, the figure sized to
    the panels (a fixed 9 in width left a third to a half of a lab-tank snapshot blank)."""
    x0, x1, y0, y1 = box
    r = (y1 - y0) / (x1 - x0)
    if r >= 0.75:
        w = min(4.0, 4.5 / r)
        return (1, n), (n * (w + 1.4), w * r + 0.9), w
    w = min(8.0 if r > 0.15 else 12.0, 4.0 / r)
    return (n, 1), (w + 2.0, n * (w * r + 0.5) + 0.4), w


def snapshots(run, times, out_dir) -> list[Path]:
    """One PNG per time with three panels: phase, |v| and pressure."""
    out_dir = Path(out_dir)
    dp = float(run["attrs"]["dp"])
    phase = run["phase"]
    box = tank_box(run)
    (rows, cols), figsize, width = _layout(box, 3)
    size = max(0.05, (0.9 * dp * width * 72 / (box[1] - box[0])) ** 2)  # a particle's area, pt^2
    paths = []
    for t in times:
        k = _frame_at(run, t)
        on = shown(run, k)
        fluid = on & (phase <= Phase.SEDIMENT)
        solid = on & (phase > Phase.SEDIMENT)
        pos = run["position"][k]
        speed = np.linalg.norm(run["velocity"][k], axis=-1)
        # "compressed", not constrained: the latter sized the margins before the equal aspect
        # widened the panels, which cut the y label off a stacked (dam break) snapshot
        fig, axes = plt.subplots(rows, cols, figsize=figsize, sharex=True, sharey=True,
                                 layout="compressed", squeeze=False)
        axes = axes.ravel()
        colors = [PHASE_COLORS[Phase(p)] for p in phase[on]]
        axes[0].scatter(pos[on, 0], pos[on, 1], c=colors, s=size, lw=0)
        sm = plt.cm.ScalarMappable(cmap=matplotlib.colors.ListedColormap(list(PHASE_COLORS.values())),
                                   norm=matplotlib.colors.BoundaryNorm(np.arange(5) - 0.5, 4))
        cb = fig.colorbar(sm, ax=axes[0], ticks=range(4))
        cb.ax.set_yticklabels([p.name.lower() for p in PHASE_COLORS])
        axes[0].set_title("phase")
        for ax, val, label, cmap, low in ((axes[1], speed, "|v| (m/s)", "viridis", 0.0),
                                          (axes[2], run["pressure"][k], "pressure (Pa)",
                                           "coolwarm", None)):
            ax.scatter(pos[solid, 0], pos[solid, 1], c="0.3", s=size, lw=0)
            sc = ax.scatter(pos[fluid, 0], pos[fluid, 1], c=val[fluid], s=size, lw=0, cmap=cmap,
                            vmin=low)
            fig.colorbar(sc, ax=ax, label=label)
            ax.set_title(label.split(" ")[0])
        for ax in axes:
            ax.set(aspect="equal", xlim=box[:2], ylim=box[2:])
        for ax in axes[::cols]:
            ax.set_ylabel("y (m)")
        for ax in axes[-cols:]:
            ax.set_xlabel("x (m)")
        excluded = int((~on[:int(run["attrs"]["n_fluid"])]).sum())
        gone = f", {excluded} excluded particle(s) not shown" if excluded else ""
        fig.suptitle(f"t = {run['time'][k]:.3f} s{gone}")
        path = out_dir / f"snapshot_t{run['time'][k]:.3f}.png"
        paths.append(_save(fig, path, dpi=110))
    return paths


def dam_break_curves(run):
    """Front x(t) and residual column height h(t) of a dam-break run, column width a."""
    nf = int(run["attrs"]["n_fluid"])
    dp = float(run["attrs"]["dp"])
    pos = run["position"][:, :nf]
    x = per_frame(observe.front, pos, dp=dp)
    hgt = per_frame(observe.column_height, pos, dp=dp)
    a = x[0]
    return run["time"], x, hgt, a


MIN_POINTS = 2  # data points within the run below which an eq. 26 error is not given


def error_label(error: float, n: int) -> str:
    """"eq. 26 error 4.2 %", or why there is none: a run that stopped (or a short t_end) ends
    before the data's second point, and an error of one point or none is no figure."""
    if n < MIN_POINTS or not np.isfinite(error):
        return f"eq. 26 error n/a: {n} point(s) in the run"
    return f"eq. 26 error {100 * error:.1f} %"


def martin_moyce(run, out_dir, g: float = 9.81):
    """Front Z(T) and residual height H(tau) against Martin & Moyce Tables 2 and 6, with eq. 26;
    the front as run and shifted by the experiment's fixed start lag (data.MM_START_LAG_T)."""
    t, x, hgt, a = dam_break_curves(run)
    with warnings.catch_warnings(), np.errstate(all="ignore"):  # a stopped run: too few points
        warnings.simplefilter("ignore", RuntimeWarning)
        err = data.martin_moyce_errors(t, x, hgt, a=a, g=g)
    few = dict(front=err["n_front"] < MIN_POINTS, height=err["n_height"] < MIN_POINTS)
    for key in ("front", "front_raw", "front_shifted", "height"):
        if few[key.split("_")[0]]:
            err[key] = float("nan")  # not a number of one point or none: see `error_label`
    T, Z = data.martin_moyce_front()
    tau, H = data.martin_moyce_height()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
    lag = err["start_lag_T"]
    ax1.plot(t * np.sqrt(2 * g / a), x / a, "-", c="0.55", lw=1,
             label=f"sphjax as run ({error_label(err['front_raw'], err['n_front'])})")
    ax1.plot(np.r_[0.0, t * np.sqrt(2 * g / a) + lag], np.r_[x[0], x] / a, "-",
             label=f"sphjax started dT = {lag:g} later, the experiment's start lag "
                   f"({error_label(err['front'], err['n_front'])})")
    ax1.plot(T, Z, "ko", mfc="none", label="Martin & Moyce 1952, Table 2")
    ax1.plot(T, 1 + 2 * T, ":", c="0.6", label="Ritter (shallow water) 1 + 2T")
    ax1.set(xlabel="T = t sqrt(2g/a)", ylabel="Z = x / a", xlim=(0, max(T.max(), 3.5) * 1.05),
            ylim=(0.9, Z.max() * 1.3), title="surge front")
    ax2.plot(t * np.sqrt(g / a), hgt / (2 * a), "-",
             label=f"sphjax ({error_label(err['height'], err['n_height'])})")
    ax2.plot(tau, H, "ko", mfc="none", label="Martin & Moyce 1952, Table 6")
    ax2.set(xlabel="tau = t sqrt(g/a)", ylabel="H = h / (2a)", title="residual column height")
    for ax in (ax1, ax2):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    path = Path(out_dir) / "martin_moyce.png"
    _save(fig, path)
    return path, err


ENERGY_DECADES = 12  # the log axis of kinetic_energy.png spans at most this below the peak


def energy(run, out_dir):
    """Kinetic energy (eq. 27) of the fluid against time, log scale down to 1e-12 of its peak
    (a fluid at rest at t = 0 has E_k ~ 1e-30, which stretched the axis over 30 decades), values
    below drawn at that floor; a linear axis when E_k is nowhere positive."""
    nf = int(run["attrs"]["n_fluid"])
    m = run["mass"][:nf]
    ek = per_frame(observe.kinetic_energy, run["velocity"][:, :nf], mass=m)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    _energy_lines(ax, run["time"], ek[None])
    ax.set(xlabel="t (s)", ylabel="E_k (J/m)", title="kinetic energy, eq. 27")
    ax.grid(alpha=0.3)
    path = Path(out_dir) / "kinetic_energy.png"
    _save(fig, path)
    return path


def _energy_lines(ax, t, ek, labels=(), colors=()):
    """Rows of `ek` (M, F) against t as `energy` draws them: log axis at most ENERGY_DECADES
    below the peak, values below at that floor; linear when E_k is nowhere positive."""
    peak = float(np.nanmax(ek)) if np.isfinite(ek).any() else 0.0
    floor = peak * 10.0 ** -ENERGY_DECADES
    for m, e in enumerate(ek):
        kw = dict(label=labels[m] if labels else None, c=colors[m] if len(colors) else None)
        ax.semilogy(t, np.maximum(e, floor), **kw) if peak > 0 else ax.plot(t, e, **kw)
    if peak > 0:
        ax.set_ylim(max(floor, ek[ek >= floor].min() / 2), peak * 2)


def _sediment_arrays(run):
    nf = int(run["attrs"]["n_fluid"])
    phase = run["phase"][:nf]
    vol = run["mass"][:nf][None, :] / run["density"][:, :nf]
    return nf, phase == Phase.SEDIMENT, vol


def sediment(run, stations, profile_times, out_dir, *, h: float):
    """Sediment height at stations vs time (smooth and naive), and surface profiles at times.
    Returns the largest |smooth - naive| over every station and frame, m."""
    import jax.numpy as jnp

    nf, sed, vol = _sediment_arrays(run)
    dp = float(run["attrs"]["dp"])
    pos = run["position"][:, :nf]
    b = 2.0 * h
    st = np.asarray(stations, float)
    smooth = per_frame(observe.sediment_height, pos, vol, sediment=sed, x0=st, b=b)
    naive = per_frame(observe.naive_sediment_height, pos, sediment=sed, x0=st, dp=dp)
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    for k, x0 in enumerate(st):
        line, = ax.plot(run["time"], smooth[:, k], label=f"x = {x0:g} m (smooth)")
        ax.plot(run["time"], naive[:, k], ":", c=line.get_color(), label=f"x = {x0:g} m (highest particle)")
    ax.set(xlabel="t (s)", ylabel="sediment height (m)", title="sediment height at stations")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, Path(out_dir) / "sediment_stations.png")

    xs = np.linspace(pos[0, :, 0].min(), pos[0, :, 0].max(), 200)
    fig, ax = plt.subplots(figsize=(7, 3.5), constrained_layout=True)
    frames, note = profile_frames(run["time"], [0.0, *profile_times])
    for k, when in frames.items():
        prof = observe.sediment_height(jnp.asarray(pos[k]), jnp.asarray(vol[k]), jnp.asarray(sed), xs, b)
        fs = observe.free_surface_height(jnp.asarray(pos[k]), jnp.asarray(vol[k]),
                                         jnp.ones(nf, bool), xs, b)
        line, = ax.plot(xs, prof, label=f"sediment, {when}")
        ax.plot(xs, fs, "--", c=line.get_color(), lw=0.8, label=f"free surface, {when}")
    ax.set(xlabel="x (m)", ylabel="y (m)", title="surface profiles (smooth column integrals)"
           + (f"\n{note}" if note else ""))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, Path(out_dir) / "sediment_profiles.png")
    ok = np.isfinite(naive)
    return float(np.max(np.abs(smooth - naive)[ok])) if ok.any() else float("nan")


def vectors(run, t, out_dir):
    """Velocity vectors over the pressure field at time t (excluded particles left out)."""
    k = _frame_at(run, t)
    nf = int(run["attrs"]["n_fluid"])
    pos, vel, p = run["position"][k], run["velocity"][k], run["pressure"][k]
    on = shown(run, k)
    fluid = np.flatnonzero(on[:nf])
    solid = nf + np.flatnonzero(on[nf:])
    box = tank_box(run)
    r = (box[3] - box[2]) / (box[1] - box[0])
    w = min(8.0, 5.5 / r)  # the panel's width, in: the figure sized to it (aspect equal)
    fig, ax = plt.subplots(figsize=(w + 1.8, w * r + 0.9), constrained_layout=True)
    size = max(0.05, (0.6 * float(run["attrs"]["dp"]) * w * 72 / (box[1] - box[0])) ** 2)
    sc = ax.scatter(pos[fluid, 0], pos[fluid, 1], c=p[fluid], s=size, cmap="coolwarm", lw=0)
    ax.scatter(pos[solid, 0], pos[solid, 1], c="0.3", s=size, lw=0)
    arrows = fluid[::max(1, len(fluid) // 1500)]
    q = ax.quiver(pos[arrows, 0], pos[arrows, 1], vel[arrows, 0], vel[arrows, 1], width=0.0015)
    fastest = np.max(np.linalg.norm(vel[arrows], axis=-1), initial=0.0)
    if fastest > 0:  # (at rest the arrows have no length to key: quiver's scale is 0)
        speed = round_down(fastest)
        ax.quiverkey(q, 0.95, 1.03, speed, f"{speed:g} m/s", labelpos="W", coordinates="axes")
    fig.colorbar(sc, ax=ax, label="pressure (Pa)")
    ax.set(aspect="equal", xlim=box[:2], ylim=box[2:], xlabel="x (m)", ylabel="y (m)")
    ax.set_title(f"velocity and pressure, t = {run['time'][k]:.3f} s", loc="left")
    path = Path(out_dir) / f"vectors_t{run['time'][k]:.3f}.png"
    _save(fig, path)
    return path


def round_down(v: float) -> float:
    """1, 2 or 5 times a power of ten, the largest not above v (1 for v <= 0): the speed of a
    vector picture's key arrow."""
    if not v > 0:
        return 1.0
    e = 10.0 ** np.floor(np.log10(v))
    return float(max(m * e for m in (1, 2, 5) if m * e <= v * (1 + 1e-9)))


def front_vs_data(run, dataset: str, out_dir) -> float:
    """Sediment front against a data set of `data.DATASETS`, with the eq. 26 error."""
    nf, sed, _ = _sediment_arrays(run)
    dp = float(run["attrs"]["dp"])
    x = np.array([np.nanmax(p[sed, 0]) + 0.5 * dp for p in run["position"][:, :nf]])
    t_obs, x_obs = data.DATASETS[dataset]()
    err = data.front_error(t_obs, x_obs, run["time"], x)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    ax.plot(run["time"], x, label=f"sphjax (eq. 26 error {100 * err['error']:.1f} % over {err['n']} points)")
    ax.plot(t_obs, x_obs, "k.", ms=3, label=dataset)
    ax.set(xlabel="t (s)", ylabel="front x (m)", xlim=(0, run["time"][-1] * 1.05),
           title=f"front vs {dataset}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, Path(out_dir) / f"front_vs_{dataset}.png")
    if dataset == "rondon_loose":
        profiles_vs_rondon(run, out_dir)
    return err["error"]


def profiles_vs_rondon(run, out_dir) -> dict:
    """Granular surface (smooth sediment height) against the Rondon et al. profiles, eq. 26 on
    the profile points thicker than 2 mm, at each profile time within the run."""
    import jax.numpy as jnp

    nf, sed, vol = _sediment_arrays(run)
    h = float(run["attrs"]["h"])
    errs = {}
    fig, ax = plt.subplots(figsize=(7, 3.8), constrained_layout=True)
    for t, (px, py) in data.rondon_loose_profiles().items():
        if t > run["time"][-1] + 1e-9:
            continue
        k = _frame_at(run, t)
        sim = np.asarray(observe.sediment_height(jnp.asarray(run["position"][k, :nf]),
                                                 jnp.asarray(vol[k]), jnp.asarray(sed), px, 2 * h))
        thick = py > 2e-3
        errs[t] = observe.relative_rms(py[thick], sim[thick])
        line, = ax.plot(px, py, "o", ms=3, label=f"Rondon t = {t:g} s")
        ax.plot(px, sim, "-", c=line.get_color(), label=f"sphjax (eq. 26 {100 * errs[t]:.0f} %)")
    ax.set(xlabel="x (m)", ylabel="granular surface (m)", title="loose column profiles")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, Path(out_dir) / "profiles_vs_rondon_loose.png")
    return errs


def _ensemble_file(path, *fields):
    """What every picture of an ensemble.h5 reads: (t, n_fluid, dp, phase, mass, the varied keys,
    their values, the members' labels "key = value, ..."), then the fluid's part of each of
    `fields` (B, F, Nf, ...)."""
    import h5py

    with h5py.File(path, "r") as f:
        nf = int(f.attrs["n_fluid"])
        values, keys = f["ensemble/values"][()], list(f["ensemble"].attrs["keys"])
        labels = [", ".join(f"{k} = {x:.3g}" for k, x in zip(keys, v)) for v in values]
        return (f["time"][()], nf, float(f.attrs["dp"]), f["phase"][:nf], f["mass"][:nf], keys,
                values, labels, *(f[name][:, :, :nf] for name in fields))


def ensemble_members(path, out_dir):
    """ensemble_members.png: every member's kinetic energy (eq. 27) and water front (the fluid's
    without water) against time, the picture of any ensemble (one without stations had none)."""
    t, nf, dp, phase, mass, _, values, labels, pos, vel = _ensemble_file(path, "position",
                                                                         "velocity")
    shape = pos.shape[:2]  # (B, F)
    ek = per_frame(observe.kinetic_energy, vel.reshape(-1, nf, 2), mass=mass).reshape(shape)
    water = phase == Phase.WATER
    fluid = "water" if water.any() else "fluid"
    fronts = per_frame(observe.front, pos.reshape(-1, nf, 2), dp=dp,
                       mask=water if water.any() else None).reshape(shape)
    colors = plt.cm.viridis(np.linspace(0, 0.85, len(values)))  # not viridis' pale yellow end
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    _energy_lines(a1, t, ek, labels, colors)
    for m, x in enumerate(fronts):
        a2.plot(t, x, c=colors[m], label=labels[m])
    a1.set(xlabel="t (s)", ylabel="E_k (J/m)", title="kinetic energy, eq. 27")
    a2.set(xlabel="t (s)", ylabel="front x (m)", title=f"{fluid} front (foremost particle + dp/2)")
    a2.ticklabel_format(axis="y", useOffset=False)
    for ax in (a1, a2):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    path = Path(out_dir) / "ensemble_members.png"
    _save(fig, path)
    return path


def ensemble_summary(path, stations, times, out_dir, *, h: float):
    """Sediment height at the stations vs time for every member, and the scour depth at the
    first station and the water front at `times` against the (first) varied parameter."""
    t, nf, dp, phase, mass, keys, values, labels, pos, rho = _ensemble_file(path, "position",
                                                                           "density")
    sed = phase == Phase.SEDIMENT
    water = phase == Phase.WATER
    b = 2.0 * h
    heights = per_frame(observe.sediment_height, pos.reshape(-1, nf, 2), (mass / rho).reshape(-1, nf),
                        sediment=sed, x0=np.asarray(stations, float), b=b)
    heights = heights.reshape(pos.shape[0], pos.shape[1], -1)  # (B, F, S)
    fronts = np.array([[p[water, 0].max() + 0.5 * dp if water.any() else np.nan for p in pm]
                       for pm in pos])
    fig, axes = plt.subplots(1, len(stations), figsize=(5 * len(stations), 4),
                             constrained_layout=True, squeeze=False)
    colors = plt.cm.viridis(np.linspace(0, 1, len(values)))
    for s, ax in enumerate(axes[0]):
        for m, label in enumerate(labels):
            ax.plot(t, heights[m, :, s], c=colors[m], label=label)
        ax.set(xlabel="t (s)", ylabel="sediment height (m)", title=f"x = {stations[s]:g} m")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    _save(fig, Path(out_dir) / "ensemble_stations.png")
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    out = {}
    frames, note = profile_frames(t, times)
    if note:
        fig.suptitle(note)
    for k, when in frames.items():
        scour = heights[:, 0, 0] - heights[:, k, 0]
        a1.plot(values[:, 0], scour, "o-", label=when)
        a2.plot(values[:, 0], fronts[:, k], "o-", label=when)
        out[f"scour_x{stations[0]:g}_t{t[k]:.2f}"] = scour.tolist()
        out[f"front_t{t[k]:.2f}"] = fronts[:, k].tolist()
    a1.set(xlabel=keys[0], ylabel=f"scour depth at x = {stations[0]:g} m (m)", title="scour")
    a2.set(xlabel=keys[0], ylabel="water front (m)", title="front")
    for ax in (a1, a2):
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    _save(fig, Path(out_dir) / "ensemble_summary.png")
    return out


PROBE_PANELS = (("water_level", "water level (m)"), ("sediment_level", "sediment level (m)"),
                ("pressure", "pressure (Pa)"), ("velocity", "velocity (m/s)"))


def probes(run, out_dir) -> dict:
    """probes.png: the probes' series against time, one panel per kind present (velocity: u
    solid, v dashed). Returns the peak of each pressure sensor, {probe_<name>_max_Pa: value}."""
    g = run.get("probes")
    if not g or len(g["time"]) < 2:
        return {}
    kinds = [(k, label) for k, label in PROBE_PANELS if k in g["kinds"].values()]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(8, 2.6 * len(kinds)), sharex=True,
                             constrained_layout=True, squeeze=False)
    peaks = {}
    for ax, (kind, label) in zip(axes[:, 0], kinds):
        for n in g["names"]:
            if g["kinds"][n] != kind:
                continue
            v = g["series"][n]
            if kind == "velocity":
                line, = ax.plot(g["time"], v[:, 0], lw=0.8, label=f"{n} u")
                ax.plot(g["time"], v[:, 1], "--", lw=0.8, c=line.get_color(), label=f"{n} v")
            else:
                ax.plot(g["time"], v, lw=0.8, label=n)
            if kind == "pressure":
                peaks[f"probe_{n}_max_Pa"] = float(np.max(v))
        ax.set_ylabel(label)
        ax.legend(fontsize=7, ncol=4)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    every = g["attrs"]["interval"]
    axes[0, 0].set_title(f"probes, sampled every {every:.3g} s")
    _save(fig, Path(out_dir) / "probes.png", dpi=110)
    return peaks
