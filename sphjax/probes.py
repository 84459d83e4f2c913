"""Gauges and sensors: the `[[probes]]` of a case file (`validate` checks the tables for
`case.validate`), read from the particle state like the observables of `observe.py` (pure jnp:
usable inside jit, under vmap and grad).

`make_probes(cfg, particles)` returns `sample(state, params) -> {name: value}`; value () for a
level gauge or a pressure sensor, (2,) (u, v) for a velocity probe. `rollout.simulate(...,
probes=sample, on_probes=...)` evaluates it after every step inside the compiled scan (the chunk
returns the stacked samples with its state: no extra host round trip) and the host keeps every
k-th step, k = max(1, round(probe_interval / dt)) (`keep`): the samples lie exactly on steps, at
the interval k dt (the requested `probe_interval` rounded to whole steps; 0: every step).
Sampling every step and dropping on the host costs a few (P, Nf) sums per step, small against
the step itself, and keeps one compiled chunk for every interval.

How each kind reads the particles (as DualSPHysics' MeasureTool documents its own), with
Nf the fluid particles (water and sediment; boundary particles never enter), V_j = m_j / rho_j
their areas, h the smoothing length:

- water_level (x): the thickness of all fluid at station x, m, `observe.free_surface_height`:
    H(x) = sum_j V_j w1(x_j - x),  w1 a normalised biweight in x of half-width b = 2h,
  the column integral of fluid area smoothed over +-2h; within b of a side wall the bump is
  divided by its part inside the tank, so a gauge at the wall reads the layer, not half of it.
  It equals the surface height of a layer resting on the floor; where the flow is a breaking
  wave it reads the fluid volume per unit length (air pockets lower it, detached splashes above
  the column raise it), unlike a threshold on the kernel sum along the vertical (MeasureTool).
  Differentiable in every particle position.
- sediment_level (x): the same over the sediment particles only (`observe.sediment_height`).
- pressure (x, y): the Shepard-normalised kernel interpolation of the fluid pressure, each
  particle's Tait pressure (eos.pressure with its phase's rho0) carried hydrostatically from its
  height to the sensor's (the static-wall form of Adami, Hu & Adams 2012, their equation 27, as in
  `boundaries.wall_pressure`):
    p(x, y) = sum_j V_j W_j (p_j + rho_j g (y_j - y)) / (sum_j V_j W_j + eps),
  W_j = Wendland C2 of |r_j - (x, y)| with smoothing length h_s = smoothing x h (the key
  `smoothing`, default 1: the simulation's kernel, support 2h), or h_s = radius / 2 (the key
  `radius`, m: the support's radius, a sensor of one physical size at every dp, which a
  resolution study needs: a reading tied to h shrinks with dp); eps = 1e-6 W(0) dp^2
  (boundaries.EPS_SUPPORT) fades the reading to 0 when no fluid particle is in the support.
  A wider reading (smoothing 2, support 4h, as TrixiParticles.jl reads the wall sensors of its
  2D dam-break validation) averages the few particles that carry an impact's first spike with
  their neighbours: a sensor of finite size rather than a point. A sensor on a wall sits where
  the kernel is cut by the wall (the fluid's side of the support holds a half, in a corner a
  quarter): the normalisation divides that out, and the hydrostatic term makes a still fluid read
  rho g (H - y) exactly, also at a point below the first fluid row (e.g. 3 mm above the floor,
  under the first row's centre at dp/2), where a bare average would read the pressure at the
  mean height of the particles in its support (in a corner ~0.4 h higher: 2.6 % low in a 0.5 m
  still tank at dp 0.025, measured). Not clamped at 0 (a negative reading is the fluid's own
  tension or noise); a lone particle in the support is read at its own (noisy) pressure. The
  wall particles' pressures are not used. With smoothing 1 the reading is a point value
  (the transducer of an experiment averages over its face).
- velocity (x, y): the same Shepard interpolation of the fluid velocity (u, v), m/s, 0 with no
  fluid in the support.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from . import kernels, observe
from .boundaries import EPS_SUPPORT
from .physics import eos
from .schema import NONNEG, POS, CaseError, check_table
from .state import Phase

UNITS = {"water_level": "m", "sediment_level": "m", "pressure": "Pa", "velocity": "m/s"}

PROBE_KINDS = tuple(UNITS)
PROBE_SCHEMA = {  # [[probes]] (the docstring above says how each kind reads the particles)
    "name": ("str", None, None),
    "kind": ("str", None, PROBE_KINDS),
    "x": ("float", None, NONNEG),
    "y": ("float", None, NONNEG),  # pressure and velocity points only
    "smoothing": ("float", None, POS),  # pressure and velocity: the reading's h / the case's h
    "radius": ("float", None, POS),  # pressure and velocity: the reading's support radius, m
}
POINT_KINDS = ("pressure", "velocity")  # the kinds that take a point (x, y); levels take x only


def validate(probes, cfg) -> list[dict]:
    """[[probes]] tables -> list of dicts (name, kind, x, y: None for level gauges)."""
    if not isinstance(probes, list):
        raise CaseError(f"probes = {probes!r}: expected [[probes]] tables")
    out = [_validate_probe(i, p, cfg) for i, p in enumerate(probes)]
    seen = set()
    for i, p in enumerate(out):
        if p["name"] in seen:
            raise CaseError(f"probes.{i}.name = {p['name']!r}: used by an earlier probe; "
                            f"names must be unique")
        seen.add(p["name"])
    _check_columns(out)
    return out


def _check_columns(specs):
    """Every probe's CSV columns (`columns`) unique: a velocity probe `v` writes v_u and v_v,
    which a probe named v_u would overwrite in probes.csv and make ambiguous in calibration."""
    owner = {}
    for i, s in enumerate(specs):
        for col in columns([s]):
            if col in owner:
                raise CaseError(f"probes.{i}.name = {s['name']!r}: its column {col!r} is also a "
                                f"column of probes.{owner[col]} (a velocity probe v writes v_u "
                                f"and v_v); rename one of them")
            owner[col] = i


def _validate_probe(i, p, cfg) -> dict:
    out = check_table(f"probes.{i}", p, PROBE_SCHEMA)
    for key, wanted in (("name", "a string"), ("kind", f"one of {', '.join(PROBE_KINDS)}"),
                        ("x", NONNEG)):
        if key not in out:
            raise CaseError(f"probes.{i}.{key}: missing; it is required ({wanted})")
    name = out["name"]
    if not name.replace("_", "").isalnum() or not name.isascii() or name == "time":
        raise CaseError(f"probes.{i}.name = {name!r}: expected letters, digits and _ "
                        f"(a dataset and CSV column name), not 'time'")
    point = out["kind"] in POINT_KINDS
    if point and "y" not in out:
        raise CaseError(f"probes.{i}.y: missing; a {out['kind']} probe is a point (x, y), m")
    for key in ("y", "smoothing", "radius"):
        if not point and key in out:
            raise CaseError(f"probes.{i}.{key} = {out[key]!r}: a {out['kind']} gauge reads a "
                            f"whole column at x; give x only")
    if out["kind"] == "sediment_level" and not cfg["has_sediment"]:
        raise CaseError(f"probes.{i}.kind = 'sediment_level': the case has no sediment block")
    L, H = cfg["tank.length"], cfg["tank.height"]
    if out["x"] > L + 1e-9:
        raise CaseError(f"probes.{i}.x = {out['x']!r}: outside the tank (0..{L} m)")
    if point and out["y"] > H + 1e-9:
        raise CaseError(f"probes.{i}.y = {out['y']!r}: outside the tank (0..{H} m)")
    if "smoothing" in out and "radius" in out:
        raise CaseError(f"probes.{i}.radius = {out['radius']!r}: give smoothing (in units of the "
                        f"case's h) or radius (m), not both")
    out.setdefault("y", None)
    out.setdefault("radius", None)
    out.setdefault("smoothing", 1.0 if point and out["radius"] is None else None)
    return out


def reading_h(spec, h: float) -> float:
    """The smoothing length of a point probe's reading, m: radius / 2 (a sensor of that physical
    size at every dp) or smoothing x h (tied to the case's h)."""
    if spec["radius"] is not None:
        return spec["radius"] / kernels.SUPPORT
    return spec["smoothing"] * h


def columns(specs) -> list[str]:
    """Column names of the probes' series, in case order: a probe's name, or name_u, name_v for
    a velocity probe (probes.csv, and the `probe:<column>` quantities of calibration)."""
    def of(s):
        return [f"{s['name']}_u", f"{s['name']}_v"] if s["kind"] == "velocity" else [s["name"]]

    return [c for s in specs for c in of(s)]


def column_units(specs) -> dict[str, str]:
    """{column: unit} of `columns(specs)` (UNITS of each probe's kind: a pressure sensor's in
    Pa, a level gauge's in m, a velocity probe's name_u and name_v in m/s)."""
    return {c: UNITS[s["kind"]] for s in specs for c in columns([s])}


def flat(samples: dict, specs, xp=jnp):
    """Samples (each (...,) or (..., 2)) as one array (..., C) in `columns` order."""
    return xp.concatenate([samples[s["name"]] if s["kind"] == "velocity"
                           else samples[s["name"]][..., None] for s in specs], axis=-1)


def every(interval: float, dt: float) -> int:
    """Steps between two kept samples: max(1, round(interval / dt)); interval 0: every step."""
    return max(1, int(round(interval / dt)))


def keep(times, samples: dict, *, dt: float, every: int):
    """The samples of the steps n = t / dt that are multiples of `every` (host, numpy)."""
    n = np.rint(np.asarray(times) / dt).astype(np.int64)
    m = n % every == 0
    return np.asarray(times)[m], {k: np.asarray(v)[m] for k, v in samples.items()}


def shepard_weights(points, pos, vol, h):
    """V_j W(|r_j - point|, h) of every fluid particle for every point, (P, Nf), 1 at most a
    few; h a float or (P, 1), one per point; differentiable also where a particle sits on a
    point (sqrt behind a double where)."""
    d = pos[None, :, :] - points[:, None, :]
    r2 = jnp.sum(d * d, axis=-1)
    r = jnp.where(r2 > 0, jnp.sqrt(jnp.where(r2 > 0, r2, 1.0)), 0.0)
    return vol[None, :] * kernels.w(r / h, h)


def shepard(weights, eps):
    """Shepard-normalised weights w_j / (sum_j w_j + eps) per point, (P, Nf): a field f then
    reads sum_j w_j f_j / (sum_j w_j + eps), 0 where no particle is in the support."""
    return weights / (jnp.sum(weights, axis=1, keepdims=True) + eps)


def make_probes(cfg, particles):
    """sample(state, params) -> {name: value} for the validated config's [[probes]]."""
    from .case import h_of

    specs = cfg["probes"]
    h, dp = h_of(cfg), cfg["dp"]
    dtype = jnp.dtype(cfg["precision"])
    phase = np.asarray(particles.phase)
    nf = int(np.sum(phase <= Phase.SEDIMENT))
    mass = jnp.asarray(particles.mass[:nf], dtype)
    rho0 = jnp.asarray(particles.rho0[:nf], dtype)
    masks = dict(water_level=jnp.ones(nf, bool),
                 sediment_level=jnp.asarray(phase[:nf] == Phase.SEDIMENT))
    level = {kind: observe.free_surface_height if kind == "water_level" else observe.sediment_height
             for kind in masks}
    walls = (0.0, cfg["tank.length"])

    by_kind = {kind: [s for s in specs if s["kind"] == kind] for kind in UNITS}

    def sample(state, params):
        pos, rho = state.position[:nf], state.density[:nf]
        vol = mass / rho
        out = {}
        for kind in masks:
            if by_kind[kind]:
                xs = jnp.asarray([s["x"] for s in by_kind[kind]], dtype)
                mask = masks[kind] if state.active is None else masks[kind] & state.active[:nf]
                vals = level[kind](pos, vol, mask, xs, 2.0 * h, walls)
                out.update({s["name"]: vals[i] for i, s in enumerate(by_kind[kind])})
        for kind in ("pressure", "velocity"):
            if not by_kind[kind]:
                continue
            pts = jnp.asarray([[s["x"], s["y"]] for s in by_kind[kind]], dtype)
            hs = jnp.asarray([[reading_h(s, h)] for s in by_kind[kind]], dtype)  # (P, 1)
            eps = EPS_SUPPORT * kernels.alpha_d(hs) * dp * dp
            # an excluded particle (parked 3h above the tank) weighs nothing, whatever the support
            weight = vol if state.active is None else jnp.where(state.active[:nf], vol, 0.0)
            w = shepard(shepard_weights(pts, pos, weight, hs), eps)
            if kind == "pressure":
                p = eos.pressure(rho, rho0, params.c0)   # (Nf,), carried to each sensor's y:
                lift = pos[None, :, 1] - pts[:, 1:2]    # (P, Nf) y_j - y, m
                carried = p[None, :] + rho[None, :] * params.gravity * lift
                vals = jnp.sum(w * carried, axis=1)
            else:
                vals = w @ state.velocity[:nf]
            out.update({s["name"]: vals[i] for i, s in enumerate(by_kind[kind])})
        return out

    return sample


def recorder(cfg, particles, *, dt: float, write):
    """The keyword arguments of `rollout.simulate` that record the case's probes: `probes` (the
    sample function) and `on_probes(times, samples)`, which keeps every k-th step and hands the
    kept ones to write(times, samples) (e.g. io.RunWriter.write_probes). {} without probes."""
    if not cfg["probes"]:
        return {}
    k = every(cfg["probe_interval"], dt)

    def on_probes(times, samples):
        t, s = keep(times, samples, dt=dt, every=k)
        if len(t):
            write(t, s)

    return dict(probes=make_probes(cfg, particles), on_probes=on_probes)
