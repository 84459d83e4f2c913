"""The checks a validated case passes beyond its schema (case.SCHEMA: each key's type and
range), each raising CaseError with one line: the blocks inside the tank and apart, a particle
count that memory can hold and frames that a run file can, the gate beside the blocks, stations
inside the tank, plot and profile times inside the run, the sediment's viscosity cap, a time
step that an explicit run can take, and for a new run a name and a probe interval (`new_run`).
The lattice every particle sits on (`lattice`). And the warnings about a valid case (a low c0,
block sides off the dp lattice, a t_end between two frames).
`case.validate` and `case.load` call them; `case.build` takes its step bound from `timestep`.
"""
from __future__ import annotations

import math
import sys

from . import integrate
from .schema import CaseError


def rheology(cfg):
    """A viscosity cap above the sediment's mu_B (noted when it clips Bingham-Cross's mu_0)."""
    if not cfg["has_sediment"]:
        return
    law, mu_b, cap = cfg["sediment.law"], cfg["sediment.mu_B"], cfg["sediment.mu_max"]
    if law != "newtonian" and cap <= mu_b:
        raise CaseError(f"sediment.mu_max = {cap}: must exceed sediment.mu_B = {mu_b}")
    if law == "bingham_cross" and cap < 1000.0 * mu_b:
        print(f"note: sediment.mu_max = {cap} Pa s caps the Bingham-Cross mu_0 = 1000 mu_B = "
              f"{1000 * mu_b:g} Pa s", file=sys.stderr)


NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


def new_run(cfg):
    """The checks of a case about to run that a run read back from its run.h5 (`case.of_run`,
    made before they existed) is not held to: a name that can name the default output folder,
    a probe interval within the run."""
    name = cfg["name"]
    if not name or not set(name) <= NAME_CHARS or name.strip(".") == "":
        raise CaseError(f"name = {name!r}: expected letters, digits, '_', '-' or '.' (it names "
                        f"the output folder, runs/<name>)")
    if cfg["probe_interval"] > cfg["t_end"]:
        raise CaseError(f"probe_interval = {cfg['probe_interval']}: must not exceed t_end = "
                        f"{cfg['t_end']}")


def geometry(cfg):
    """Blocks inside the tank, at least 2 dp across, not overlapping; output within the run."""
    L, H, dp = cfg["tank.length"], cfg["tank.height"], cfg["dp"]
    for i, b in enumerate(cfg["blocks"]):
        if b["x"] + b["width"] > L + 1e-9 or b["y"] + b["height"] > H + 1e-9:
            raise CaseError(f"blocks.{i} = x {b['x']}..{b['x'] + b['width']} m, y {b['y']}.."
                            f"{b['y'] + b['height']} m: outside the tank (0..{L} m, 0..{H} m)")
        for side, (_, n) in zip(("width", "height"), block_cells(b, dp)):
            if n < 2:
                raise CaseError(f"dp = {dp}: too coarse, blocks.{i}.{side} = {b[side]} m holds "
                                f"{n} particle(s) across; need dp <= {b[side] / 2}")
        for j, other in enumerate(cfg["blocks"][:i]):
            if _overlap(_span(b), _span(other)):  # their lattices would put particles on each other
                raise CaseError(f"blocks.{i} = {_shown(_span(b))}: overlaps blocks.{j} = "
                                f"{_shown(_span(other))}; fluid blocks may touch, not overlap")
    if cfg["output_interval"] > cfg["t_end"]:
        raise CaseError(f"output_interval = {cfg['output_interval']}: must not exceed "
                        f"t_end = {cfg['t_end']}")


def _span(b):
    """A block's rectangle ((x0, x1), (y0, y1)), m."""
    return (b["x"], b["x"] + b["width"]), (b["y"], b["y"] + b["height"])


def _overlap(a, b, tol=1e-9) -> bool:
    """Whether two rectangles share area (sides that only touch do not)."""
    return all(lo1 < hi2 - tol and lo2 < hi1 - tol for (lo1, hi1), (lo2, hi2) in zip(a, b))


def _shown(span) -> str:
    (x0, x1), (y0, y1) = span
    return f"x {x0:g}..{x1:g} m, y {y0:g}..{y1:g} m"


def lattice(lo: float, hi: float, dp: float) -> tuple[int, int]:
    """The cells of the tank's dp lattice (centres (i + 1/2) dp from x = 0, y = 0) whose centre
    lies in [lo, hi): (the first i, their count). Every particle of a case sits on it: a block,
    the gate and the walls each take the cells whose centres fall in them, so that neighbours
    are dp apart wherever they meet, whatever dp. (Blocks were filled from their own corner
    with round(side / dp) rows, and the gate placed at gate.x + dp/2: at the paper's dp 0.007
    the lab case's water column ended 0.71 dp from the gate, at dp 0.006 its water rows sat
    0.67 dp above the bed's, and at dp 0.02 the gate stood 1.5 dp from the water.)"""
    first = math.ceil(lo / dp - 0.5 - 1e-6)
    return first, max(math.ceil(hi / dp - 0.5 - 1e-6) - first, 0)


def block_cells(b, dp) -> tuple[tuple[int, int], tuple[int, int]]:
    """((first column, columns), (first row, rows)) of a block on the lattice."""
    return (lattice(b["x"], b["x"] + b["width"], dp), lattice(b["y"], b["y"] + b["height"], dp))


def gate_cells(cfg) -> tuple[int, tuple[int, int]]:
    """(first column, (first row, rows)) of the gate: the two lattice columns from gate.x on,
    the rows from gate.bottom to gate.height."""
    dp = cfg["dp"]
    return (lattice(cfg["gate.x"], cfg["gate.x"] + 2 * dp, dp)[0],
            lattice(cfg["gate.bottom"], cfg["gate.height"], dp))


def particle_count(cfg) -> int:
    """The particles `build` makes (fluid, walls, gate), counted from the blocks, the tank and
    dp without building them."""
    dp = cfg["dp"]
    fluid = 0
    for b in cfg["blocks"]:
        (_, nx), (_, ny) = block_cells(b, dp)
        fluid += nx * ny
    nx, ny = lattice(0.0, cfg["tank.length"], dp)[1], lattice(0.0, cfg["tank.height"], dp)[1]
    walls = (nx + 4) * (ny + 2) - nx * ny  # `_walls`: two rows beyond the sides and the floor
    gate = 2 * gate_cells(cfg)[1][1] if cfg["gate"] else 0
    return fluid + walls + gate


# One float32 step takes ~2.4 kB of memory per particle (XLA's memory analysis of the compiled
# step of still_tank at dp 0.01 and 0.005: 2.2 kB of temporaries, the pair terms over ~48
# neighbour slots, and 0.26 kB of state and list); a rollout needs more (the scan's carries,
# the frames). 5e7 particles would need 120 GB for one step: more than an 80 GB H100 or this
# 128 GB host holds, and about all of a 141 GB H200. float64 doubles the bytes, halving it.
MAX_PARTICLES = 50_000_000


def size(cfg):
    """Refuse a case too large for memory before `build` allocates its arrays (a too-fine dp
    otherwise ends in a MemoryError deep in numpy or XLA)."""
    limit = MAX_PARTICLES // (2 if cfg["precision"] == "float64" else 1)
    n = particle_count(cfg)
    if n > limit:
        finest = cfg["dp"] * math.sqrt(n / limit)  # the count goes as 1 / dp^2
        raise CaseError(f"dp = {cfg['dp']:g}: the case would have {n:.3g} particles, over the "
                        f"{limit:.0e} that memory can hold in {cfg['precision']} (a float32 "
                        f"step takes ~2.4 kB per particle); use dp >= {1.05 * finest:.2g}")
    frames = frame_count(cfg)
    if frames > MAX_FRAMES:  # each frame a snapshot of every particle in run.h5
        raise CaseError(f"output_interval = {cfg['output_interval']:g}: {frames:.3g} frames to "
                        f"t_end = {cfg['t_end']:g} s, over {MAX_FRAMES:.0e}; use output_interval "
                        f">= {cfg['t_end'] / MAX_FRAMES:.2g} s")


MAX_FRAMES = 100_000


def frame_count(cfg) -> int:
    """The frames after t = 0 a run writes: to t_end, or the first frame past it."""
    return math.ceil(cfg["t_end"] / cfg["output_interval"] - 1e-9)


def gate(cfg):
    """The gate (two columns of particles, gate.x .. gate.x + 2 dp, from gate.bottom up to
    gate.height) must stand inside the tank and beside the fluid blocks, not through them."""
    if not cfg["gate"]:
        return
    L, H, dp = cfg["tank.length"], cfg["tank.height"], cfg["dp"]
    g, bottom, top = cfg["gate.x"], cfg["gate.bottom"], cfg["gate.height"]
    if not 0.0 < g or g + 2 * dp > L + 1e-9 or top > H + 1e-9:
        raise CaseError(f"gate.x = {g}, gate.height = {top}: the gate must stand inside the "
                        f"tank: 0 < gate.x <= {L - 2 * dp:g} m (its two particle columns, 2 dp "
                        f"wide, inside the {L} m tank), gate.height <= {H} m")
    if bottom >= top:
        raise CaseError(f"gate.bottom = {bottom}: must be below gate.height = {top}")
    gate = (g, g + 2 * dp), (bottom, top)
    for i, b in enumerate(cfg["blocks"]):
        if _overlap(gate, _span(b)):
            raise CaseError(f"gate.x = {g}: the gate ({_shown(gate)}) cuts through blocks.{i} "
                            f"({_shown(_span(b))}); place it beside the block (gate.x) or above "
                            f"it (gate.bottom)")


def stations(cfg):  # (x >= 0 is the schema's rule)
    L = cfg["tank.length"]
    for x in cfg["observe.stations"]:
        if x > L + 1e-9:
            raise CaseError(f"observe.stations = {cfg['observe.stations']}: station x = {x} "
                            f"is outside the tank (0..{L} m)")


TIME_LISTS = ("observe.profile_times", "plot.times")


def times(cfg, overridden):
    """Profile and plot times inside the run. A case's own times past a t_end shortened by
    --set are let through (a short trial run of a shipped case: the plots show the last frame
    for them), so this needs the --set keys (`overridden`), and `load` calls it: a run's config
    read back from run.h5 was checked when it was loaded to run."""
    shortened = "t_end" in overridden
    for key in TIME_LISTS:
        late = [t for t in cfg[key] if t > cfg["t_end"] + 1e-9]
        if late and (key in overridden or not shortened):
            raise CaseError(f"{key} = {cfg[key]}: t = {late[0]} s is after the run's end "
                            f"(t_end = {cfg['t_end']} s)")


def c0_warning(cfg) -> str | None:
    """WCSPH needs c0 >= 10 max|v| ~ 10 sqrt(2 g H) to keep density errors near 1 %. A lower c0
    is allowed (fast rough runs) but warned about: the error it causes is not a crash."""
    top = max(b["y"] + b["height"] for b in cfg["blocks"])
    need = 10.0 * math.sqrt(2.0 * cfg["gravity"] * top)
    if cfg["c0"] < need:
        return (f"warning: c0 = {cfg['c0']} m/s is below 10 sqrt(2 g H) = {need:.3g} m/s "
                f"(H = {top} m): density errors above ~1 % expected; set c0 >= {need:.3g}")
    return None


def lattice_warnings(cfg, tolerance: float = 0.005) -> list[str]:
    """Blocks are filled with the cells of the dp lattice whose centres lie in them (`lattice`:
    a side of 7.14 dp from a lattice line gets 7): a side off the lattice by more than
    `tolerance` (relative) is built shorter or longer than the case says, and a corner off it by
    more than `tolerance` of the side is built moved by up to dp/2 (block corners sit on lattice
    lines), either of which shifts results between resolutions. Warned about, not refused.
    (0.5 %: the Birnbaum lock, 0.2 m, is built 0.2016 m long at the calibration's dp 0.0084,
    0.8 % more fluid, which moves the fitted front's eq. 26 by about as much as the fit's last
    steps.)"""
    dp, out = cfg["dp"], []
    for i, b in enumerate(cfg["blocks"]):
        cells = block_cells(b, dp)
        n = [k for _, k in cells]
        built = [k * dp for k in n]
        sides = (b["width"], b["height"])
        corner = [first * dp for first, _ in cells]
        moved = max(abs(c - b[key]) / side for c, key, side in zip(corner, "xy", sides))
        if any(abs(m - side) > tolerance * side for m, side in zip(built, sides)):
            out.append(f"warning: blocks.{i} = {b['width']} x {b['height']} m is "
                       f"{b['width'] / dp:.2f} x {b['height'] / dp:.2f} dp (dp = {dp}): built as "
                       f"{n[0]} x {n[1]} particles = {built[0]:.4g} x {built[1]:.4g} m; "
                       f"a dp that divides both sides avoids this")
        elif moved > tolerance:  # the right size, moved: its corner is between lattice lines
            out.append(f"warning: blocks.{i}'s corner (x, y) = ({b['x']}, {b['y']}) m is "
                       f"({b['x'] / dp:.2f}, {b['y'] / dp:.2f}) dp (dp = {dp}), off the lattice: "
                       f"built from ({corner[0]:.4g}, {corner[1]:.4g}) m; a dp that divides "
                       f"x and y avoids this")
    return out


def end_warning(cfg) -> str | None:
    """A t_end that is not a whole number of frames: the run goes on to the next frame."""
    n = frame_count(cfg)
    end = n * cfg["output_interval"]
    if end > cfg["t_end"] * (1 + 1e-6):
        return (f"warning: t_end = {cfg['t_end']} s is not a whole number of output_interval = "
                f"{cfg['output_interval']} s: the run ends at its frame {n}, t = {end:.6g} s")
    return None


def warnings(cfg) -> list[str]:
    """Every warning about a valid case: low c0, block sides off the dp lattice, a t_end between
    two frames."""
    return [w for w in (c0_warning(cfg), end_warning(cfg)) if w] + lattice_warnings(cfg)


def _viscous_top(cfg):
    """(key, rho / mu) of the most viscous fluid: the one that sets the viscous limit."""
    tops = [("water.mu", cfg["water.rho0"] / cfg["water.mu"] if cfg["water.mu"] > 0 else math.inf)]
    if cfg["has_sediment"]:
        key = "sediment.mu_B" if cfg["sediment.law"] == "newtonian" else "sediment.mu_max"
        tops.append((key, cfg["sediment.rho0"] / cfg[key]))
    return min(tops, key=lambda t: t[1])


def timestep(cfg) -> float:
    """dt_max of the case at t = 0 (eq. 19-21 and the viscous limit); a viscosity whose viscous
    limit leaves too small a step is refused (in `validate`: before any output is made)."""
    from .case import h_of   # (case imports this module)

    h = h_of(cfg)
    key, rho_over_mu = _viscous_top(cfg)
    bound = dict(max_accel=cfg["gravity"] or 1.0, max_c=cfg["c0"], max_m=0.0,
                 alpha=cfg["alpha"], beta=cfg["beta"], cfl=cfg["cfl"])
    dt_max = integrate.step_bound(h, min_rho_over_mu=rho_over_mu, **bound)
    dt_acoustic = integrate.step_bound(h, min_rho_over_mu=math.inf, **bound)
    if dt_acoustic < MIN_DT:  # no viscosity to blame (the old message named water.mu)
        force = math.sqrt(h / bound["max_accel"]) < h / (cfg["c0"] * (1.0 + 0.6 * cfg["alpha"]))
        keys = ("cfl", "gravity") if force else ("cfl", "c0", "alpha")
        given = ", ".join(f"{k} = {cfg[k]:g}" for k in keys)
        fix = "lower gravity" if force else "lower c0 or alpha"
        raise CaseError(f"{given}: the step of eq. 19-21 is dt = {dt_acoustic:.2g} s, below the "
                        f"{MIN_DT:g} s floor of an explicit run; raise cfl or dp, or {fix}")
    floor = max(MIN_DT, dt_acoustic / MAX_VISCOUS_SLOWDOWN)
    if dt_max < floor:
        cap = cfg[key] * dt_max / floor  # dt_max ~ 1 / mu
        below = (f"below the {MIN_DT:g} s floor of an explicit run" if floor == MIN_DT else
                 f"over {MAX_VISCOUS_SLOWDOWN:g}x below the acoustic step {dt_acoustic:.2g} s")
        raise CaseError(f"{key} = {cfg[key]:g}: the viscous limit 0.125 h^2 rho / mu gives "
                        f"dt = {dt_max:.2g} s, {below}; use {key} <= {cap:.3g} Pa s at this "
                        f"dp, or raise dp")
    return dt_max


MIN_DT = 1e-7  # s: below this an explicit run is refused (a too-high viscosity cap)
MAX_VISCOUS_SLOWDOWN = 100.0  # a viscosity cap may shrink dt this much below the acoustic step
