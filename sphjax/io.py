"""HDF5 output (h5py), written frame by frame, plus an XDMF side file for ParaView.

Layout of `run.h5` (F frames, N particles, fluid rows first):
  /time      (F,)       s
  /position  (F, N, 2)  m
  /velocity  (F, N, 2)  m/s
  /density   (F, N)     kg/m^3
  /pressure  (F, N)     Pa (Tait EOS of each particle's phase)
  /active    (F, N)     int8, 0 for a fluid particle excluded by that frame (scenes that exclude)
  /phase     (N,)       int8, sphjax.Phase codes: 0 water, 1 sediment, 2 wall, 3 gate
  /mass      (N,)       kg per m of depth
  /exclusions (E, 6)    particle, time s, x m, y m, |v| m/s, rho/rho0 of each excluded particle
  root attributes: case (the case file's text), case_source (the case as given: a path or a
  packaged name), overrides (joined by spaces), override_list (one string per --set), dp, h,
  dt, n_fluid, n_frames (planned, t = 0 included), version, status ("running" while it runs,
  "complete", "interrupted at t = ... s (SIGTERM)", or the message it stopped with).
  /probes    only with [[probes]] (sphjax/probes.py says how each reads the particles):
    /probes/time    (T,)     s, the sampled steps (every `every_steps`-th step, from t = 0)
    /probes/<name>  (T,)     m (water_level, sediment_level) or Pa (pressure); (T, 2) m/s (u, v)
                    for velocity; attributes kind, units, x (and y for point probes), m
    group attributes: interval (s, = every_steps dt), every_steps, probe_interval (as asked)

Crash safety. The file is written in HDF5's single-writer/multiple-reader mode (SWMR, libver
"latest"): the library orders its writes so that the file on disk is consistent after each
flush, whenever the writer dies. A frame is written field by field and `/time` last: `/time`'s
length is the number of complete frames, and a frame cut off by a kill (a field one frame
longer than /time) is never read back (`read_run` slices every field to /time). A run killed
(SIGKILL, power) leaves status "running" and the SWMR flag set: h5py then opens it with
`h5py.File(path, "r", swmr=True)` (read_run does), and `sphjax run --resume` rewrites it whole.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .physics import eos
from .xdmf import FIELDS, write_xdmf
from .schema import CaseError

EXCLUSION_COLUMNS = ("particle", "time", "x", "y", "speed", "rho_ratio")


def _growing(f, name, tail=(), dtype="f4", chunk_rows=1):
    """A dataset of 0 rows that grows along its first axis (SWMR datasets must be chunked)."""
    return f.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail, dtype=dtype,
                            chunks=(chunk_rows,) + tail)


def _append(ds, rows):
    """rows (n, ...) appended to ds, flushed (SWMR: visible to a reader, and on disk in
    order)."""
    k = ds.shape[0]
    ds.resize((k + len(rows),) + ds.shape[1:])
    ds[k:] = rows
    ds.flush()


class OutputError(RuntimeError):
    """A frame could not be written (a full disk, a quota, a file system gone read-only): the
    message names the file, the frame and the system's reason."""


def _guarded(method):
    """method, its OSError (h5py's, the system's) turned into OutputError naming the file."""
    def wrapper(self, *args, **kw):
        try:
            return method(self, *args, **kw)
        except OSError as e:
            raise OutputError(f"writing frame {len(self.times)} to {self.path} failed: "
                              f"{e}") from None
    wrapper.__doc__ = method.__doc__
    return wrapper


class RunWriter:
    """run.h5 of a run (the layout above), frame by frame. A resume (`sphjax run --resume`)
    makes a new writer and copies the earlier run's complete frames into it (`copy_from`)."""

    def __init__(self, path, scene, particles, cfg, params, version: str):
        self.path = Path(path)
        self.f = f = h5py.File(self.path, "w", libver="latest")
        self.n = scene.n_total
        self.rho0 = particles.rho0
        self.c0 = float(params.c0)
        self.times = []
        self.excluded = 0  # rows of /exclusions written
        _growing(f, "time", dtype="f8", chunk_rows=256)
        for name, dim in FIELDS.items():
            _growing(f, name, (self.n, dim) if dim else (self.n,))
        if scene.stop_after_excluded > 0:
            _growing(f, "active", (self.n,), dtype="i1")
        _growing(f, "exclusions", (len(EXCLUSION_COLUMNS),), dtype="f8", chunk_rows=64
                 ).attrs["columns"] = list(EXCLUSION_COLUMNS)
        f["phase"] = particles.phase.astype(np.int8)
        f["mass"] = particles.mass
        f.attrs.update(case=cfg.get("_text", ""), case_source=str(cfg.get("_source", "")),
                       **_overrides(cfg), dp=scene.dp, h=scene.h, dt=scene.dt,
                       n_fluid=scene.n_fluid, n_frames=scene.n_frames + 1, version=version,
                       status="running")
        if cfg.get("probes"):
            _create_probes(f, cfg, scene.dt)
        f.swmr_mode = True  # no new objects from here on: every dataset above exists
        f.flush()

    @_guarded
    def write_probes(self, times, samples: dict):
        """Append probe samples: times (T,) s, {name: (T,) or (T, 2)} (probes.recorder);
        /probes/time last, as a frame's /time."""
        g = self.f["probes"]
        for name in samples:
            _append(g[name], np.asarray(samples[name]))
        _append(g["time"], np.asarray(times))

    @_guarded
    def write(self, state, exclusions=()):
        """Frame of `state`, with the exclusion records (rollout.simulate's) not yet written."""
        rho = np.asarray(state.density, np.float64)
        data = dict(position=np.asarray(state.position), velocity=np.asarray(state.velocity),
                    density=rho, pressure=np.asarray(eos.pressure(rho, self.rho0, self.c0)))
        if state.active is not None and "active" in self.f:
            data["active"] = np.asarray(state.active, np.int8)
        for name, arr in data.items():
            _append(self.f[name], arr[None])
        self._exclusions(exclusions)
        _append(self.f["time"], np.array([float(state.time)]))  # the frame is complete
        self.f.flush()
        self.times.append(float(state.time))
        write_xdmf(self.path, self.times, self.n)

    def _exclusions(self, records):
        new = list(records)[self.excluded:]
        if new:
            _append(self.f["exclusions"], np.array([[r[c] for c in EXCLUSION_COLUMNS]
                                                    for r in new], np.float64))
            self.excluded += len(new)

    def copy_from(self, src, frames: int):
        """The first `frames` frames of an earlier run's file `src` (an open h5py.File), its
        exclusions and its probe samples up to the last of them, as they were written: a
        resume's start."""
        t_last = float(src["time"][frames - 1])
        for k in range(frames):
            for name in (*FIELDS, "active"):
                if name in self.f:
                    _append(self.f[name], src[name][k:k + 1])
            _append(self.f["time"], src["time"][k:k + 1])
            self.times.append(float(src["time"][k]))
        rows = src["exclusions"][()] if "exclusions" in src else np.zeros((0, 6))
        rows = rows[rows[:, 1] <= t_last]
        if len(rows):
            _append(self.f["exclusions"], rows)
        self.excluded = len(rows)
        if "probes" in src:  # up to the last frame copied, as read_run cuts a killed run's
            g = _read_probes(src["probes"], t_last + 0.5 * float(src.attrs["dt"]))
            self.write_probes(g["time"], g["series"])
        self.f.flush()  # (the XDMF file is written once the file has its own name: `renamed`)

    def renamed(self, path):
        """The file now lies at `path` (a resume's, renamed over the run.h5 it copied)."""
        self.path = Path(path)
        write_xdmf(self.path, self.times, self.n)

    def close(self, status="complete", exclusions=()):
        """exclusions: rollout.simulate's records (those not yet written are added)."""
        self._exclusions(exclusions)
        self.f.attrs.modify("status", status)
        self.f.close()

    def abandon(self, status: str):
        """Close after a failed write, as far as the disk lets it: the status, then the file;
        what fails here is left (the frames before are on disk, /time counts them)."""
        abandon(self.f, status)


def abandon(f, status: str) -> None:
    """A writer's file `f` closed after a failed write (RunWriter.abandon, EnsembleWriter's)."""
    for act in (lambda: f.attrs.modify("status", status), f.close):
        try:
            act()
        except (OSError, RuntimeError, ValueError):
            pass


def _overrides(cfg) -> dict:
    """The --set overrides as attributes: `overrides` joined by spaces, and `override_list`, one
    string each, the only form that keeps a value with a space (`plot.times=[0.3, 0.64]`)."""
    given = [str(o) for o in cfg.get("_overrides", [])]
    return dict(overrides=" ".join(given), override_list=np.array(given, dtype=h5py.string_dtype()))


def _create_probes(f, cfg, dt: float):
    from . import probes

    g = f.create_group("probes", track_order=True)
    k = probes.every(cfg["probe_interval"], dt)
    g.attrs.update(interval=k * dt, every_steps=k, probe_interval=cfg["probe_interval"],
                   names=[s["name"] for s in cfg["probes"]])
    g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8").attrs["units"] = "s"
    for spec in cfg["probes"]:
        tail = (2,) if spec["kind"] == "velocity" else ()
        ds = g.create_dataset(spec["name"], shape=(0,) + tail, maxshape=(None,) + tail, dtype="f4")
        ds.attrs.update({k: v for k, v in spec.items() if v is not None and k != "name"},
                        units=probes.UNITS[spec["kind"]])


def write_probes_csv(run: dict, path):
    """probes.csv: a comment line with the units, then columns time (s) and one per probe in the
    case's order, velocity as name_u, name_v (`probes.columns`). Nothing without /probes."""
    g = run.get("probes")
    if not g:
        return None
    cols, head, units = [g["time"][:, None]], ["time"], ["time s"]
    for n in g["names"]:
        v, u = g["series"][n], g["units"][n]
        parts = [f"{n}_u", f"{n}_v"] if v.ndim == 2 else [n]
        cols.append(v if v.ndim == 2 else v[:, None])
        head += parts
        units += [f"{c} {u}" for c in parts]
    np.savetxt(path, np.hstack(cols), delimiter=",", fmt="%.7g", comments="",
               header=f"# units: {', '.join(units)}\n" + ",".join(head))
    return Path(path)


def read_run(path) -> dict:
    """Every dataset of a run file as numpy arrays, plus the root attributes under 'attrs'.
    The positions of particles excluded in a frame (`/active` 0) read as NaN. Only complete
    frames are read (/time's length: a frame a kill cut off is left out). A file that is
    not a run's (not HDF5, truncated, a dataset or attribute missing) is a one-line CaseError
    naming it, not h5py's OSError or a KeyError deep in the plots."""
    try:
        with open_run(path) as f:
            _check_layout(f, path)
            return _read(f)
    except OSError as e:  # h5py's reason is the text in its message's parentheses
        reason = str(e).partition("(")[2].rstrip(")") or str(e)
        if Path(path).is_file() and Path(path).stat().st_size == 0:
            reason = "the file is empty"
        raise CaseError(f"{path}: cannot be read as HDF5 ({reason}); {RUN_FILE}") from None


def open_run(path):
    """h5py.File(path, "r"), or, for the file of a run that was killed (its SWMR flag still
    set, which a plain open refuses), the same file opened as SWMR's reader."""
    try:
        return h5py.File(path, "r")
    except OSError as e:
        if "already open for write" not in str(e):
            raise
        return h5py.File(path, "r", swmr=True)


RUN_FILE = "expected the run.h5 that `sphjax run` writes"
RUN_ATTRS = ("dp", "n_fluid")  # what the plots read besides the datasets


def _check_layout(f, path):
    """The datasets and attributes of the layout above, with one frame count and one particle
    count between them (a field may hold one frame more than /time: the frame a kill cut
    off)."""
    for name in ("time", *FIELDS, "phase", "mass"):
        if not isinstance(f.get(name), h5py.Dataset):
            raise CaseError(f"{path}: no /{name} dataset; {RUN_FILE} (/time, "
                            f"/{', /'.join(FIELDS)}, /phase, /mass)")
    for name in RUN_ATTRS:
        if name not in f.attrs:
            raise CaseError(f"{path}: no `{name}` attribute; {RUN_FILE}")
    frames, n = f["time"].shape[0], f["phase"].shape[0]
    for name in [*FIELDS, *(["active"] if "active" in f else [])]:  # (F, N, ...) each
        shape = f[name].shape
        if shape[0] not in (frames, frames + 1) or shape[1:2] != (n,):
            raise CaseError(f"{path}: /{name} has shape {shape}, not ({frames}, {n}, "
                            f"...) as /time ({frames} frames) and /phase ({n} particles); "
                            f"{RUN_FILE}")


def root_attrs(f) -> dict:
    """The root attributes of an open run (or ensemble) file, byte strings as str."""
    return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}


def _read(f) -> dict:
    frames = f["time"].shape[0]
    per_frame = (*FIELDS, "active")
    out = {k: (f[k][:frames] if k in per_frame else f[k][()])
           for k in f.keys() if isinstance(f[k], h5py.Dataset)}
    out["attrs"] = root_attrs(f)
    if "exclusions" in out and frames:  # a cut-off frame's exclusions are left out with it
        out["exclusions"] = out["exclusions"][out["exclusions"][:, 1] <= out["time"][-1]]
    if "active" in out:  # excluded particles: NaN positions, which observe.py ignores
        gone = out["active"] == 0
        out["position"] = np.where(gone[..., None], np.nan, out["position"])
    if "probes" in f:  # a killed run (still "running") may hold the cut-off frame's samples
        t_last = float(out["time"][-1]) if frames else 0.0
        cut = frames > 0 or out["attrs"].get("status") == "running"
        out["probes"] = _read_probes(f["probes"], t_last + 0.5 * float(f.attrs.get("dt", 0.0))
                                     if cut else np.inf)
    return out


def _read_probes(g, t_max: float) -> dict:
    """/probes as {"time": (T,) s, "series": {name: (T,) or (T, 2)}, "names": in case order,
    "kinds", "units": {name: str}, "attrs": the group's attributes}: the samples up to t_max
    (a killed run's: its last complete frame)."""
    names = [str(n) for n in g.attrs["names"]]
    t = g["time"][()]  # (a probe cut off in its write may hold more rows: /probes/time counts)
    keep = int(np.searchsorted(t, t_max, side="right"))  # (t_max: a float32 frame's t + dt/2)
    return dict(time=t[:keep], series={n: g[n][:keep] for n in names}, names=names,
                kinds={n: str(g[n].attrs["kind"]) for n in names},
                units={n: str(g[n].attrs["units"]) for n in names}, attrs=dict(g.attrs))


class EnsembleWriter:
    """`ensemble.h5`: the run layout with a leading member axis B on every per-frame dataset:
    /time (F,), /position (B, F, N, 2), /velocity (B, F, N, 2), /density (B, F, N),
    /pressure (B, F, N); /phase (N,), /mass (N,); /ensemble/values (B, V) of the varied keys
    (attribute `keys`, V names). Root attributes as in run.h5. Written as run.h5 is (SWMR,
    /time last: its length is the number of complete frames)."""

    def __init__(self, path, scene, particles, cfg, keys, values, c0s, version: str):
        self.path = Path(path)
        self.f = h5py.File(path, "w", libver="latest")
        self.times = []
        n, b = scene.n_total, len(values)
        self.rho0, self.c0s = particles.rho0, np.asarray(c0s, float)
        _growing(self.f, "time", dtype="f8", chunk_rows=256)
        for name, dim in FIELDS.items():
            shape = (b, 0, n, dim) if dim else (b, 0, n)
            self.f.create_dataset(name, shape=shape, maxshape=(b, None) + shape[2:], dtype="f4",
                                  chunks=(1, 1) + shape[2:])
        self.f["phase"] = particles.phase.astype(np.int8)
        self.f["mass"] = particles.mass
        ens = self.f.create_group("ensemble")
        ens["values"] = np.asarray(values, float)
        ens.attrs["keys"] = list(keys)
        self.f.attrs.update(case=cfg.get("_text", ""), case_source=str(cfg.get("_source", "")),
                            **_overrides(cfg), dp=scene.dp, h=scene.h, dt=scene.dt,
                            n_fluid=scene.n_fluid, n_frames=scene.n_frames + 1,
                            version=version, status="running")
        self.f.swmr_mode = True
        self.f.flush()

    @_guarded
    def write(self, states):
        rho = np.asarray(states.density, np.float64)
        p = np.stack([np.asarray(eos.pressure(r, self.rho0, c)) for r, c in zip(rho, self.c0s)])
        data = dict(position=np.asarray(states.position), velocity=np.asarray(states.velocity),
                    density=rho, pressure=p)
        self._frame(data, float(np.asarray(states.time)[0]))

    def _frame(self, data: dict, t: float):
        """One frame of every member, (B, N, ...) per field; /time last."""
        for name, arr in data.items():
            ds = self.f[name]
            k = ds.shape[1]
            ds.resize((ds.shape[0], k + 1) + ds.shape[2:])
            ds[:, k] = arr
            ds.flush()
        _append(self.f["time"], np.array([t]))
        self.f.flush()
        self.times.append(t)

    def copy_from(self, src, frames: int):
        """The first `frames` frames of an earlier ensemble's file `src` (open): a resume's
        start."""
        for k in range(frames):
            self._frame({name: src[name][:, k] for name in FIELDS}, float(src["time"][k]))

    def abandon(self, status: str):
        abandon(self.f, status)

    def renamed(self, path):
        """The file now lies at `path` (a resume's, renamed over the ensemble.h5 it copied)."""
        self.path = Path(path)

    def close(self, status="complete"):
        self.f.attrs.modify("status", status)
        self.f.close()
