"""HDF5 output (h5py), written frame by frame, plus an XDMF side file for ParaView.

Layout of `run.h5` (F frames, N particles, fluid rows first):
  /time      (F,)       s
  /position  (F, N, 2)  m
  /velocity  (F, N, 2)  m/s
  /density   (F, N)     kg/m^3
  /pressure  (F, N)     Pa (Tait EOS of each particle's phase)
  /phase     (N,)       int8, sphjax.Phase codes: 0 water, 1 sediment, 2 wall, 3 gate
  /mass      (N,)       kg per m of depth
  root attributes: case (the case file text), overrides (joined by spaces), override_list (one
  string per --set), dp, h, dt, n_fluid, version, status ("running", "complete" or the
  instability message).
  /probes    only with [[probes]] (sphjax/probes.py says how each reads the particles):
    /probes/time    (T,)     s, the sampled steps (every `every_steps`-th step, from t = 0)
    /probes/<name>  (T,)     m (water_level, sediment_level) or Pa (pressure); (T, 2) m/s (u, v)
                    for velocity; attributes kind, units, x (and y for point probes), m
    group attributes: interval (s, = every_steps dt), every_steps, probe_interval (as asked)
Each frame is flushed when written, so a killed run keeps every finished frame.
"""
from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .physics import eos
from .schema import CaseError

FIELDS = {"position": 2, "velocity": 2, "density": 0, "pressure": 0}


class RunWriter:
    def __init__(self, path, scene, particles, cfg, params, version: str):
        self.path = Path(path)
        self.f = h5py.File(self.path, "w")
        self.n = scene.n_total
        self.rho0 = particles.rho0
        self.c0 = float(params.c0)
        self.times = []
        f = self.f
        f.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
        for name, dim in FIELDS.items():
            shape = (0, self.n, dim) if dim else (0, self.n)
            f.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:], dtype="f4",
                             chunks=(1,) + shape[1:])
        f["phase"] = particles.phase.astype(np.int8)
        f["mass"] = particles.mass
        f.attrs.update(case=cfg.get("_text", ""), **_overrides(cfg),
                       dp=scene.dp, h=scene.h, dt=scene.dt, n_fluid=scene.n_fluid,
                       version=version, status="running")
        if cfg.get("probes"):
            _create_probes(f, cfg, scene.dt)
        f.flush()

    def write_probes(self, times, samples: dict):
        """Append probe samples: times (T,) s, {name: (T,) or (T, 2)} (probes.recorder)."""
        g = self.f["probes"]
        k, n = g["time"].shape[0], len(times)
        for name in ["time", *samples]:
            ds = g[name]
            ds.resize((k + n,) + ds.shape[1:])
            ds[k:] = times if name == "time" else samples[name]
        self.f.flush()

    def write(self, state):
        rho = np.asarray(state.density, np.float64)
        data = dict(position=np.asarray(state.position), velocity=np.asarray(state.velocity),
                    density=rho, pressure=np.asarray(eos.pressure(rho, self.rho0, self.c0)))
        k = self.f["time"].shape[0]
        self.f["time"].resize((k + 1,))
        self.f["time"][k] = float(state.time)
        if state.active is not None:
            if "active" not in self.f:
                self.f.create_dataset("active", shape=(0, self.n), maxshape=(None, self.n),
                                      dtype="i1", chunks=(1, self.n))
            data["active"] = np.asarray(state.active, np.int8)
        for name, arr in data.items():
            ds = self.f[name]
            ds.resize((k + 1,) + ds.shape[1:])
            ds[k] = arr
        self.f.flush()
        self.times.append(float(state.time))
        write_xdmf(self.path, self.times, self.n)

    def close(self, status="complete", exclusions=()):
        """exclusions: rollout.simulate's records, written as /exclusions (E, 6): particle,
        time s, x m, y m, |v| m/s, rho/rho0 at the moment each was taken out."""
        cols = ("particle", "time", "x", "y", "speed", "rho_ratio")
        table = np.array([[r[c] for c in cols] for r in exclusions], np.float64).reshape(-1, 6)
        self.f.create_dataset("exclusions", data=table).attrs["columns"] = list(cols)
        self.f.attrs["status"] = status
        self.f.close()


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


def write_xdmf(h5_path, times, n: int):
    """A temporal collection of polyvertex grids pointing into run.h5 (ParaView: Xdmf3 reader)."""
    name = Path(h5_path).name
    n_frames = len(times)
    grids = []
    for k in range(n_frames):
        def item(ds, dim):
            dims = f"{n} {dim}" if dim else f"{n}"
            full = f"{n_frames} {n} {dim}" if dim else f"{n_frames} {n}"
            start = f"{k} 0 0" if dim else f"{k} 0"
            count = f"1 {n} {dim}" if dim else f"1 {n}"
            stride = "1 1 1" if dim else "1 1"
            return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}">'
                    f'<DataItem Dimensions="3 {3 if dim else 2}" Format="XML">{start} {stride} {count}</DataItem>'
                    f'<DataItem Dimensions="{full}" NumberType="Float" Precision="4" Format="HDF">'
                    f'{name}:/{ds}</DataItem></DataItem>')
        attrs = "".join(
            f'<Attribute Name="{ds}" AttributeType="{"Vector" if dim else "Scalar"}" Center="Node">'
            f'{item(ds, dim)}</Attribute>' for ds, dim in FIELDS.items() if ds != "position")
        grids.append(
            f'<Grid Name="frame{k}" GridType="Uniform"><Time Value="{times[k]:.6g}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
            f'<Geometry GeometryType="XY">{item("position", 2)}</Geometry>{attrs}'
            f'<Attribute Name="phase" AttributeType="Scalar" Center="Node">'
            f'<DataItem Dimensions="{n}" NumberType="Int" Precision="1" Format="HDF">{name}:/phase'
            f'</DataItem></Attribute></Grid>')
    text = ('<?xml version="1.0"?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="run" GridType="Collection" CollectionType="Temporal">'
            + "\n".join(grids) + "</Grid></Domain></Xdmf>\n")
    Path(h5_path).with_suffix(".xdmf").write_text(text)


def read_run(path) -> dict:
    """Every dataset of a run file as numpy arrays, plus the root attributes under 'attrs'.
    The positions of particles excluded in a frame (`/active` 0) read as NaN. A file that is
    not a run's (not HDF5, truncated, a dataset or attribute missing) is a one-line CaseError
    naming it, not h5py's OSError or a KeyError deep in the plots."""
    try:
        with h5py.File(path, "r") as f:
            _check_layout(f, path)
            return _read(f)
    except OSError as e:  # h5py's reason is the text in its message's parentheses
        reason = str(e).partition("(")[2].rstrip(")") or str(e)
        if Path(path).is_file() and Path(path).stat().st_size == 0:
            reason = "the file is empty"
        raise CaseError(f"{path}: cannot be read as HDF5 ({reason}); {RUN_FILE}") from None


RUN_FILE = "expected the run.h5 that `sphjax run` writes"
RUN_ATTRS = ("dp", "n_fluid")  # what the plots read besides the datasets


def _check_layout(f, path):
    """The datasets and attributes of the layout above, with one frame count and one particle
    count between them."""
    for name in ("time", *FIELDS, "phase", "mass"):
        if not isinstance(f.get(name), h5py.Dataset):
            raise CaseError(f"{path}: no /{name} dataset; {RUN_FILE} (/time, "
                            f"/{', /'.join(FIELDS)}, /phase, /mass)")
    for name in RUN_ATTRS:
        if name not in f.attrs:
            raise CaseError(f"{path}: no `{name}` attribute; {RUN_FILE}")
    frames, n = f["time"].shape[0], f["phase"].shape[0]
    for name in [*FIELDS, *(["active"] if "active" in f else [])]:  # (F, N, ...) each
        if f[name].shape[:2] != (frames, n):
            raise CaseError(f"{path}: /{name} has shape {f[name].shape}, not ({frames}, {n}, "
                            f"...) as /time ({frames} frames) and /phase ({n} particles); "
                            f"{RUN_FILE}")


def _read(f) -> dict:
    out = {k: f[k][()] for k in f.keys() if isinstance(f[k], h5py.Dataset)}
    out["attrs"] = dict(f.attrs)
    if "active" in out:  # excluded particles: NaN positions, which observe.py ignores
        gone = out["active"] == 0
        out["position"] = np.where(gone[..., None], np.nan, out["position"])
    if "probes" in f:
        out["probes"] = _read_probes(f["probes"])
    return out


def _read_probes(g) -> dict:
    """/probes as {"time": (T,) s, "series": {name: (T,) or (T, 2)}, "names": in case order,
    "kinds", "units": {name: str}, "attrs": the group's attributes}."""
    names = [str(n) for n in g.attrs["names"]]
    return dict(time=g["time"][()], series={n: g[n][()] for n in names}, names=names,
                kinds={n: str(g[n].attrs["kind"]) for n in names},
                units={n: str(g[n].attrs["units"]) for n in names}, attrs=dict(g.attrs))


class EnsembleWriter:
    """`ensemble.h5`: the run layout with a leading member axis B on every per-frame dataset:
    /time (F,), /position (B, F, N, 2), /velocity (B, F, N, 2), /density (B, F, N),
    /pressure (B, F, N); /phase (N,), /mass (N,); /ensemble/values (B, V) of the varied keys
    (attribute `keys`, V names). Root attributes as in run.h5. Flushed every frame."""

    def __init__(self, path, scene, particles, cfg, keys, values, c0s, version: str):
        self.f = h5py.File(path, "w")
        self.times = []
        n, b = scene.n_total, len(values)
        self.rho0, self.c0s = particles.rho0, np.asarray(c0s, float)
        self.f.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8")
        for name, dim in FIELDS.items():
            shape = (b, 0, n, dim) if dim else (b, 0, n)
            self.f.create_dataset(name, shape=shape, maxshape=(b, None) + shape[2:], dtype="f4",
                                  chunks=(1, 1) + shape[2:])
        self.f["phase"] = particles.phase.astype(np.int8)
        self.f["mass"] = particles.mass
        ens = self.f.create_group("ensemble")
        ens["values"] = np.asarray(values, float)
        ens.attrs["keys"] = list(keys)
        self.f.attrs.update(case=cfg.get("_text", ""), **_overrides(cfg),
                            dp=scene.dp, h=scene.h, dt=scene.dt, n_fluid=scene.n_fluid,
                            version=version, status="running")

    def write(self, states):
        rho = np.asarray(states.density, np.float64)
        p = np.stack([np.asarray(eos.pressure(r, self.rho0, c)) for r, c in zip(rho, self.c0s)])
        data = dict(position=np.asarray(states.position), velocity=np.asarray(states.velocity),
                    density=rho, pressure=p)
        k = self.f["time"].shape[0]
        self.f["time"].resize((k + 1,))
        self.f["time"][k] = float(np.asarray(states.time)[0])
        for name, arr in data.items():
            ds = self.f[name]
            ds.resize((ds.shape[0], k + 1) + ds.shape[2:])
            ds[:, k] = arr
        self.f.flush()
        self.times.append(float(np.asarray(states.time)[0]))

    def close(self, status="complete"):
        self.f.attrs["status"] = status
        self.f.close()
