"""Observations for calibration, as CSV.

Format (header required; `#` lines are comments; one observation per row):

    quantity,t,x,value,weight
    sediment_height,0.10,0.05,0.0821,1
    free_surface,0.32,0.10,0.214,1
    water_front,0.40,,0.62,1
    sediment_front,1.32,,0.197,1

quantity: sediment_height (m, the sediment surface at station x: also what a sediment profile
at time t is, point by point), free_surface (m, top of all fluid at x), water_front or
sediment_front (m, from the back wall; x empty), probe:<column> (a [[probes]] gauge or sensor of
the case: its name, or name_u / name_v for a velocity probe, as in probes.csv; in its units;
x empty, the position is the case's). t in s; weight optional (default 1).
The shipped data sets convert to this format with `from_dataset(name)`.
"""
from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from sphjax import data
from sphjax.case import CaseError, read_text

QUANTITIES = ("sediment_height", "free_surface", "water_front", "sediment_front")
PROBE = "probe:"  # + a column of sphjax.probes.columns(cfg["probes"])
NEEDS_X = ("sediment_height", "free_surface")
NEEDS_PHASE = {"sediment_height": "sediment", "sediment_front": "sediment", "water_front": "water"}
MIN_HEIGHT = 2e-3  # m: profile points thinner than this are left out of the shipped data sets


@dataclasses.dataclass(frozen=True)
class Observations:
    quantity: tuple   # (n,) names
    t: np.ndarray     # (n,) s
    x: np.ndarray     # (n,) m (nan for fronts)
    value: np.ndarray  # (n,)
    weight: np.ndarray  # (n,)

    def __len__(self):
        return len(self.t)


def units(probe_units: dict | None = None) -> dict[str, str]:
    """{quantity: unit}: m for the heights and fronts (QUANTITIES), and each probe:<column> in
    its probe's unit, `probe_units` = sphjax.probes.column_units(cfg["probes"])."""
    return {**dict.fromkeys(QUANTITIES, "m"),
            **{PROBE + c: u for c, u in (probe_units or {}).items()}}


def until(obs: Observations, t: float) -> Observations:
    """The observations at times <= t (a horizon stage of a fit: its rollout ends there)."""
    keep = obs.t <= t + 1e-9
    return Observations(tuple(q for q, k in zip(obs.quantity, keep) if k), obs.t[keep],
                        obs.x[keep], obs.value[keep], obs.weight[keep])


def _num(text, row, col, path):  # row: the file's line number
    try:
        v = float(text)
    except ValueError:
        raise CaseError(f"{path}: line {row}, {col} = {text!r}: expected a number") from None
    if not np.isfinite(v):
        raise CaseError(f"{path}: line {row}, {col} = {text!r}: expected a finite number")
    return v


def load(path, *, t_end: float | None = None, probes=None,
         tank_length: float | None = None, relative: bool = False,
         phases=None) -> Observations:
    """Read and validate an observation CSV (one-line CaseError on any bad row).
    probes: the case's probe columns (sphjax.probes.columns) that `probe:<column>` may name;
    tank_length: the case's, m, which every station x must lie within; relative: the fit's loss
    is eq. 26, which divides by each value, so a value of 0 is an error; phases: the case's
    block phases ('water', 'sediment'), which the quantities must have (`missing_phase`)."""
    p = Path(path)
    if not p.is_file():
        raise CaseError(f"observation file {str(path)!r} not found")
    numbered = [(i, ln) for i, ln in enumerate(read_text(p, "an observation CSV").splitlines(),
                                               start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]   # i: the file's line
    try:
        rows = [(i, r) for (i, _), r in zip(numbered, csv.reader([ln for _, ln in numbered]))]
    except csv.Error as e:
        raise CaseError(f"{path}: not a readable CSV ({e})") from None
    header = [c.strip() for c in rows[0][1]] if rows else []
    if header not in (["quantity", "t", "x", "value"], ["quantity", "t", "x", "value", "weight"]):
        raise CaseError(f"{path}: header = {','.join(header)!r}: expected "
                        f"'quantity,t,x,value[,weight]'")
    q, t, x, v, w = [], [], [], [], []
    span = f"0..{t_end:g} s" if t_end is not None else "t >= 0"
    seen = {}  # (quantity, t, x) -> (line, value): one value each
    for i, r in rows[1:]:
        if len(r) > len(header):  # a shifted or merged row: its cells cannot be trusted
            raise CaseError(f"{path}: line {i}, cells = {len(r)}: expected at most "
                            f"{len(header)} ({','.join(header)})")
        r = [c.strip() for c in r] + [""] * (5 - len(r))
        if r[0].startswith(PROBE):
            _check_probe(r[0], probes, i, path)
        elif r[0] not in QUANTITIES:
            raise CaseError(f"{path}: line {i}, quantity = {r[0]!r}: expected one of "
                            f"{', '.join(QUANTITIES)}, probe:<name>")
        elif (why := missing_phase(r[0], phases)):
            raise CaseError(f"{path}: line {i}, quantity = {r[0]!r}: {why}")
        tt = _num(r[1], i, "t", path)
        if tt < 0 or (t_end is not None and tt > t_end + 1e-9):
            raise CaseError(f"{path}: line {i}, t = {tt}: outside the simulated {span} "
                            f"(raise t_end with --set t_end=...)")
        if r[0] in NEEDS_X:
            xx = _num(r[2], i, "x", path)
            if xx < 0 or (tank_length is not None and xx > tank_length + 1e-9):
                inside = f"0..{tank_length:g} m" if tank_length is not None else "x >= 0"
                raise CaseError(f"{path}: line {i}, x = {xx:g}: outside the tank ({inside})")
        elif r[2]:
            raise CaseError(f"{path}: line {i}, x = {r[2]!r}: must be empty for {r[0]}")
        else:
            xx = np.nan
        ww = _num(r[4], i, "weight", path) if r[4] else 1.0
        if ww <= 0:
            raise CaseError(f"{path}: line {i}, weight = {ww}: expected a positive number")
        vv = _num(r[3], i, "value", path)
        if relative and vv == 0:
            raise CaseError(f"{path}: line {i}, value = 0: eq. 26 (--loss eq26, the default) "
                            f"divides by the observed value; fit with --loss lsq, or leave it out")
        _check_repeat(seen, (r[0], tt, None if np.isnan(xx) else xx), i, vv, path)
        q.append(r[0]); t.append(tt); x.append(xx); v.append(vv); w.append(ww)
    if not q:
        raise CaseError(f"{path}: no observations")
    return Observations(tuple(q), np.array(t), np.array(x), np.array(v), np.array(w))


def missing_phase(quantity, phases):
    """Why the case cannot predict `quantity` (its phase has no block), or None. phases: the
    case's block phases, or None (not checked). The model's prediction would be 0 throughout."""
    need = NEEDS_PHASE.get(quantity)
    if phases is None or need is None or need in phases:
        return None
    return f"the case has no {need} block (its blocks: {', '.join(sorted(phases))})"


def _check_repeat(seen, key, i, value, path):
    """A quantity observed twice at the same t and x with two values is a typo or a merge of
    two files: a fit would split the difference silently. (The same value twice is kept.)"""
    if key in seen and seen[key][1] != value:
        q, t, x = key
        where = f"t = {t:g} s" + (f", x = {x:g} m" if x is not None else "")
        raise CaseError(f"{path}: line {i}, value = {value:g}: line {seen[key][0]} gives {q} at "
                        f"{where} the value {seen[key][1]:g}; one value per quantity, t and x")
    seen.setdefault(key, (i, value))


def _check_probe(quantity, probes, i, path):
    name = quantity[len(PROBE):]
    if probes is not None and name not in probes:
        known = ", ".join(probes) if probes else "none: add [[probes]] to the case file"
        raise CaseError(f"{path}: line {i}, quantity = {quantity!r}: no probe {name!r} in the "
                        f"case (its probes: {known})")


def save(obs: Observations, path, comment: str = ""):
    with open(path, "w") as fh:
        for line in comment.splitlines():
            fh.write(f"# {line}\n")
        fh.write("quantity,t,x,value,weight\n")
        for q, t, x, v, w in zip(obs.quantity, obs.t, obs.x, obs.value, obs.weight):
            fh.write(f"{q},{float(t)!r},{'' if np.isnan(x) else repr(float(x))},{float(v)!r},{float(w)!r}\n")


def from_dataset(name: str, *, t_end: float | None = None) -> Observations:
    """The shipped data sets in this format: 'rondon_loose' (front and the surface profiles),
    'birnbaum' (front). Points after t_end are dropped."""
    q, t, x, v = [], [], [], []
    if name == "rondon_loose":
        tf, xf = data.rondon_loose_front()
        q += ["sediment_front"] * len(tf); t += list(tf); x += [np.nan] * len(tf); v += list(xf)
        for tp, (px, py) in data.rondon_loose_profiles().items():
            thick = py > MIN_HEIGHT  # eq. 26 divides by the value: skip the vanishing tail
            px, py = px[thick], py[thick]
            q += ["sediment_height"] * len(px); t += [tp] * len(px); x += list(px); v += list(py)
    elif name == "birnbaum":
        tf, xf = data.birnbaum_front()
        q += ["sediment_front"] * len(tf); t += list(tf); x += [np.nan] * len(tf); v += list(xf)
    else:
        raise CaseError(f"--data {name!r}: not a file, nor a shipped data set (rondon_loose, birnbaum)")
    keep = [i for i, tt in enumerate(t) if t_end is None or tt <= t_end + 1e-9]
    pick = lambda a: np.array([a[i] for i in keep], float)
    return Observations(tuple(q[i] for i in keep), pick(t), pick(x), pick(v), np.ones(len(keep)))
