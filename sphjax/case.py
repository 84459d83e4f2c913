"""Case files (TOML) -> validated config -> (Scene, Particles, Params).

Every key is a dotted path (`dp`, `t_end`, `tank.length`, `blocks.0.height`, ...). The whole
file, and every `--set key=value`, is validated before any JAX work; a bad value raises
`CaseError` with one line naming the key, the value and what is allowed.
"""
from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from . import checks, integrate
from .physics import density_diffusion, eos
from . import probes as probes_mod
from .scene import Particles, Scene
from .schema import NONNEG, POS, CaseError, check_table, check_value, describe, suggest
from .state import Params, Phase


# key -> (kind, default, allowed). kind: float | int | bool | str; allowed: a rule or choices.
SCHEMA = {
    "name": ("str", "case", None),
    "description": ("str", "", None),
    "dp": ("float", None, POS),
    "h_over_dp": ("float", 1.3, (1.0, 3.0)),
    "t_end": ("float", None, POS),
    "output_interval": ("float", 0.02, POS),
    "probe_interval": ("float", 0.0, NONNEG),  # s between probe samples; 0: every step
    "c0": ("float", None, POS),
    "alpha": ("float", 0.02, NONNEG),
    "beta": ("float", 0.0, NONNEG),
    "eps_xsph": ("float", 0.5, (0.0, 1.0)),
    "gravity": ("float", 9.81, NONNEG),
    "cfl": ("float", 0.25, POS),
    "dt_margin": ("float", 1.0, (0.01, 1.0)),  # dt = dt_margin x the eq. 19-21 bound at t = 0
    "integrator": ("str", "predictor_corrector", integrate.SCHEMES),
    "stop_after_excluded": ("float", 0.01, (0.0, 1.0)),
    "precision": ("str", "float32", ("float32", "float64")),
    "tank.length": ("float", None, POS),
    "tank.height": ("float", None, POS),
    "water.rho0": ("float", 1000.0, POS),
    "water.mu": ("float", 1.0e-3, NONNEG),
    "physics.continuity": ("str", "eq12", ("eq12", "eq13")),
    "physics.pressure": ("str", "eq6", ("eq6", "eq7")),
    "physics.artificial_viscosity": ("bool", True, None),
    "physics.laminar_viscosity": ("bool", True, None),
    "physics.xsph": ("bool", True, None),
    "physics.density_diffusion": ("str", "none", density_diffusion.FORMS),
    "physics.delta": ("float", 0.1, NONNEG),
    "wall.A": ("float", 0.0, NONNEG),  # 0: Monaghan & Kos scaling 0.01 c0^2 / h
    "wall.mirror_pressure": ("bool", True, None),
    "neighbors.skin_over_dp": ("float", 0.3, NONNEG),
    "neighbors.capacity_multiplier": ("float", 1.25, (1.0, 4.0)),
    "sediment.rho0": ("float", 1650.0, POS),
    "sediment.law": ("str", "bingham_cross", ("newtonian", "bingham", "cross", "bingham_cross", "hbp")),
    "sediment.mu_B": ("float", 0.01, POS),
    "sediment.tau_B": ("float", 250.0, POS),
    "sediment.mu_max": ("float", 10.0, POS),
    "sediment.mu_0": ("float", 10.0, POS),
    "sediment.cross_K": ("float", 1.0, POS),
    "sediment.cross_m": ("float", 1.0, POS),
    "sediment.K": ("float", 0.01, POS),
    "sediment.n": ("float", 1.0, POS),
    "sediment.m_reg": ("float", 100.0, POS),
    "gate.x": ("float", None, NONNEG),
    "gate.speed": ("float", None, NONNEG),
    "gate.height": ("float", None, POS),
    "gate.bottom": ("float", 0.0, NONNEG),
    "observe.stations": ("list", [], NONNEG),
    "observe.profile_times": ("list", [], NONNEG),
    "plot.times": ("list", [], NONNEG),
    "plot.martin_moyce": ("bool", False, None),
    "plot.data": ("str", "", ("", "rondon_loose", "birnbaum")),
}
OPTIONAL_TABLES = ("gate",)  # their required keys are required only when the table is given
BLOCK_SCHEMA = {
    "phase": ("str", "water", ("water", "sediment")),
    "x": ("float", 0.0, NONNEG),
    "y": ("float", 0.0, NONNEG),
    "width": ("float", None, POS),
    "height": ("float", None, POS),
}


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def validate(raw: dict) -> dict:
    """Check a parsed case (nested dict) against SCHEMA; return a flat config with defaults."""
    raw = copy.deepcopy(raw)
    blocks = raw.pop("blocks", None)
    probes = raw.pop("probes", [])
    cfg = {}
    flat = _flatten(raw)
    for key, value in flat.items():
        if key not in SCHEMA:
            raise CaseError(f"{key} = {value!r}: unknown key{suggest(key, SCHEMA)}; "
                            f"allowed keys: {', '.join(SCHEMA)}, blocks, probes")
        kind, _, allowed = SCHEMA[key]
        cfg[key] = check_value(key, value, kind, allowed)
    present = {t: t in raw for t in OPTIONAL_TABLES}
    for key, (kind, default, _) in SCHEMA.items():
        table = key.split(".")[0]
        if key not in cfg:
            if default is None and not present.get(table, True):
                cfg[key] = None
            elif default is None:
                raise CaseError(f"{key}: missing; it is required ({describe(kind, SCHEMA[key][2])})")
            cfg[key] = copy.deepcopy(default)
    if not isinstance(blocks, list) or not blocks:
        raise CaseError(f"blocks = {blocks!r}: expected at least one [[blocks]] table")
    cfg["blocks"] = [_validate_block(i, b) for i, b in enumerate(blocks)]
    cfg["gate"] = present["gate"]
    cfg["has_sediment"] = any(b["phase"] == "sediment" for b in cfg["blocks"])
    checks.geometry(cfg)
    checks.size(cfg)
    checks.gate(cfg)
    checks.stations(cfg)
    checks.rheology(cfg)
    checks.timestep(cfg)
    cfg["probes"] = probes_mod.validate(probes, cfg)
    return cfg


def set_keys(overrides) -> set[str]:
    """The keys a list of --set key=value entries gives, with those inside an inline table
    (`--set 'plot={times=[0.5]}'` gives plot and plot.times)."""
    keys = set()
    for item in overrides:
        key, _, text = str(item).partition("=")
        keys.add(key.strip())
        try:
            value = parse_value(text.strip())
        except CaseError:
            continue
        stack = [(key.strip(), value)]
        while stack:
            prefix, v = stack.pop()
            if isinstance(v, dict):
                for k, sub in v.items():
                    keys.add(f"{prefix}.{k}")
                    stack.append((f"{prefix}.{k}", sub))
    return keys


def _validate_block(i, b):
    out = check_table(f"blocks.{i}", b, BLOCK_SCHEMA)
    for key, (kind, default, allowed) in BLOCK_SCHEMA.items():
        if key not in out:
            if default is None:
                raise CaseError(f"blocks.{i}.{key}: missing; it is required "
                                f"({describe(kind, allowed)})")
            out[key] = default
    return out


def parse_value(text: str):
    """A --set value: TOML syntax (1e-3, true, "eq13", [0.1, 0.2]); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    raw = copy.deepcopy(raw)
    for item in overrides:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected key=value, e.g. --set dp=0.02")
        key, text = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        node = raw
        for part in parts[:-1]:
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise CaseError(f"--set {key}: no {part!r} in a list of {len(node)} tables")
                node = node[int(part)]
            else:
                node = node.setdefault(part, {})
                if not isinstance(node, (dict, list)):
                    raise CaseError(f"--set {key}: {part!r} is not a table")
        if isinstance(node, list):
            raise CaseError(f"--set {key}: give a field of a block, e.g. blocks.0.width")
        _merge(node, parts[-1], parse_value(text.strip()))
    return raw


def _merge(node: dict, key: str, value):
    """node[key] = value, except that an inline table given for a table merges into it:
    `--set 'sediment={K=20.0}'` sets sediment.K and keeps the case's other sediment keys (the
    old code replaced the whole table, and the rest fell back to the defaults without a word)."""
    if isinstance(value, dict) and isinstance(node.get(key), dict):
        for k, v in value.items():
            _merge(node[key], k, v)
    else:
        node[key] = value


def load(path: str | Path | None = None, overrides: list[str] = ()) -> dict:
    """Read, override and validate a case file. path None: the packaged default case; a name
    that is not a file but is a packaged case (`lab_gate`, `dam_break.toml`) loads that."""
    packaged = resources.files("sphjax").joinpath("cases")
    if path is None:
        path = DEFAULT_CASE
    p = Path(path)
    name = p.name if p.suffix == ".toml" else f"{p.name}.toml"
    if p.is_file():
        text, source = read_text(p, "a case file"), str(path)
        where = str(p.resolve())  # (a resume from another folder still finds it)
    elif packaged.joinpath(name).is_file() and p.parent == Path("."):
        text, source = packaged.joinpath(name).read_text(), name
        where = name
    else:
        shipped = sorted(c.name for c in packaged.iterdir() if c.name.endswith(".toml"))
        raise CaseError(f"case file {str(path)!r} not found (packaged cases: {', '.join(shipped)})")
    return load_text(text, overrides, where, shown=source)


def load_text(text: str, overrides=(), where: str = "", shown: str = "a case") -> dict:
    """`load` of a case file's text (a run's own, from its run.h5, for --resume). where: the
    case as it can be loaded again (a path or a packaged name), kept as cfg["_source"]."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{shown}: not valid TOML ({e})") from None
    cfg = validate(apply_overrides(raw, list(overrides)))
    checks.new_run(cfg)
    checks.times(cfg, set_keys(overrides))
    cfg["_text"] = text
    cfg["_overrides"] = list(overrides)
    cfg["_source"] = where  # the case as `--resume` loads it again to see that it is unchanged
    return cfg


def of_run(attrs) -> dict:
    """The validated config a run was made with, from its run.h5 root attributes (`case`, the
    case file's text, and `override_list`, one string per --set; a file written before it
    has only `overrides`, joined by spaces, which splits a value with a space)."""
    return validate(apply_overrides(tomllib.loads(attrs["case"]), overrides_of(attrs)))


def overrides_of(attrs) -> list[str]:
    """The --set list a run was made with, from its run.h5 root attributes (`of_run`)."""
    if "override_list" in attrs:
        return [o.decode() if isinstance(o, bytes) else str(o) for o in attrs["override_list"]]
    return attrs["overrides"].split()


def read_text(path: Path, what: str) -> str:
    """A user's text file (a case, observations), or a one-line CaseError: not UTF-8, or not
    readable."""
    try:
        return path.read_text(encoding="utf-8-sig")  # a byte-order mark (Excel's) is dropped
    except UnicodeDecodeError as e:
        raise CaseError(f"{path}: byte 0x{e.object[e.start]:02x} at offset {e.start} is not "
                        f"UTF-8: {what} must be UTF-8 text") from None
    except OSError as e:
        raise CaseError(f"{path}: cannot be read ({e.strerror or e})") from None


DEFAULT_CASE = "lab_gate.toml"  # the paper's lab case (issue 3); dam_break.toml before


# --------------------------------------------------------------------------- build

def h_of(cfg) -> float:
    return cfg["h_over_dp"] * cfg["dp"]


def params_of(cfg, dtype="float32") -> Params:
    import jax.numpy as jnp

    h = h_of(cfg)
    wall_a = cfg["wall.A"] or 0.01 * cfg["c0"] ** 2 / h
    vals = dict(c0=cfg["c0"], alpha=cfg["alpha"], beta=cfg["beta"], eps_xsph=cfg["eps_xsph"],
                mu_water=cfg["water.mu"], gravity=cfg["gravity"], wall_A=wall_a,
                mu_B=cfg["sediment.mu_B"], tau_B=cfg["sediment.tau_B"],
                mu_max=cfg["sediment.mu_max"], mu_0=cfg["sediment.mu_0"],
                cross_K=cfg["sediment.cross_K"], cross_m=cfg["sediment.cross_m"],
                hb_K=cfg["sediment.K"], hb_n=cfg["sediment.n"], hb_m=cfg["sediment.m_reg"],
                gate_speed=cfg["gate.speed"] or 0.0, delta=cfg["physics.delta"])
    return Params(**{k: jnp.asarray(v, dtype) for k, v in vals.items()})


def _walls(cfg):
    """Two rows of boundary particles on the dp lattice outside the tank's faces (x = 0, y = 0
    and x = L, rounded onto the lattice: nx dp, `checks.lattice`), at dp/2 and 3dp/2 beyond
    them: where the fluid lattice would continue.

    The inner row is one spacing dp from the first fluid row, where the repulsion R(y) of eq. 18
    is zero, so fluid at rest is not kicked off the walls at t = 0, and the fluid's volume fills
    the tank exactly (a column of width a has its front at x = a). Both rows support the
    pressure gradient (boundaries.wall_support, with boundaries.wall_pressure). Normals point
    into the tank; the corner squares get the diagonal."""
    L, H, dp = cfg["tank.length"], cfg["tank.height"], cfg["dp"]
    nx, ny = checks.lattice(0.0, L, dp)[1], checks.lattice(0.0, H, dp)[1]
    xs = dp * (np.arange(-2, nx + 2) + 0.5)
    ys = dp * (np.arange(-2, ny) + 0.5)
    gx, gy = np.meshgrid(xs, ys)
    gx, gy = gx.ravel(), gy.ravel()
    left, right, below = gx < 0, gx > nx * dp, gy < 0
    keep = left | right | below
    gx, gy, left, right, below = gx[keep], gy[keep], left[keep], right[keep], below[keep]
    normal = np.zeros((len(gx), 2))
    normal[below, 1] = 1.0
    normal[left, 0] = 1.0
    normal[right, 0] = -1.0
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return np.stack([gx, gy], 1), normal


def _gate(cfg):
    """Two columns of gate particles, the lattice's first two from gate.x on (at gate.x + dp/2
    and + 3dp/2 when dp divides gate.x), from gate.bottom up to gate.height
    (`checks.gate_cells`), normal -x (the fluid held behind it); the repulsion of a gate is
    two-sided."""
    dp = cfg["dp"]
    col, (row, rows) = checks.gate_cells(cfg)
    ys = dp * (row + np.arange(rows) + 0.5)
    xs = dp * (col + np.array([0.5, 1.5]))
    gx, gy = np.meshgrid(xs, ys)
    pos = np.stack([gx.ravel(), gy.ravel()], 1)
    return pos, np.tile([-1.0, 0.0], (len(pos), 1))


def _block_grids(cfg):
    """Particle centres of each block, the lattice cells in it (`checks.lattice`), (n_b, 2) each."""
    dp = cfg["dp"]
    grids = []
    for b in cfg["blocks"]:
        (i0, nx), (j0, ny) = checks.block_cells(b, dp)
        gx, gy = np.meshgrid(dp * (i0 + np.arange(nx) + 0.5), dp * (j0 + np.arange(ny) + 0.5))
        grids.append(np.stack([gx.ravel(), gy.ravel()], 1))
    return grids


def _blocks(cfg):
    """Fluid positions (Nf, 2), reference densities (Nf,) and phase codes (Nf,)."""
    grids = _block_grids(cfg)
    blocks = list(zip(cfg["blocks"], grids))
    rho0 = [np.full(len(g), cfg[f"{b['phase']}.rho0"]) for b, g in blocks]
    phase = [np.full(len(g), Phase[b["phase"].upper()]) for b, g in blocks]
    return np.concatenate(grids), np.concatenate(rho0), np.concatenate(phase)


def _hydrostatic_pressure(cfg, pos):
    """p(x, y) = g * integral over the blocks above (x, y) of rho0 dy', each block as built: its
    lattice columns and rows (`checks.block_cells`; a column on the edge two blocks share is
    the one block's that holds its cell, not both's)."""
    dp, p = cfg["dp"], np.zeros(len(pos))
    column = np.round(pos[:, 0] / dp - 0.5)  # each particle's lattice column
    for b in cfg["blocks"]:
        (i0, nx), (j0, ny) = checks.block_cells(b, dp)
        inside = (column >= i0) & (column < i0 + nx)
        bottom, top = j0 * dp, (j0 + ny) * dp
        depth = np.clip(top - np.maximum(pos[:, 1], bottom), 0.0, top - bottom)
        p += np.where(inside, cfg["gravity"] * cfg[f"{b['phase']}.rho0"] * depth, 0.0)
    return p


def build(cfg):
    """(Scene, Particles, Params) of a validated config."""
    dp, h = cfg["dp"], h_of(cfg)
    fpos, frho0, fphase = _blocks(cfg)
    wpos, wnormal = _walls(cfg)
    wphase = np.full(len(wpos), Phase.WALL)
    if cfg["gate"]:
        gpos, gnormal = _gate(cfg)
        wpos, wnormal = np.concatenate([wpos, gpos]), np.concatenate([wnormal, gnormal])
        wphase = np.concatenate([wphase, np.full(len(gpos), Phase.GATE)])
    nf, nw = len(fpos), len(wpos)
    rho_f = eos.density(_hydrostatic_pressure(cfg, fpos), frho0, cfg["c0"])
    rho0 = np.concatenate([frho0, np.full(nw, cfg["water.rho0"])])
    phase = np.concatenate([fphase, wphase]).astype(np.int8)
    particles = Particles(
        position=np.concatenate([fpos, wpos]), velocity=np.zeros((nf + nw, 2)),
        density=np.concatenate([rho_f, rho0[nf:]]), mass=rho0 * dp * dp, rho0=rho0,
        phase=phase, normal=np.concatenate([np.zeros((nf, 2)), wnormal]))

    dt_max = checks.timestep(cfg)
    # dt is fixed (the scan has static lengths): a fraction dt_margin of the bound at t = 0, so
    # that it stays under the run's own bound, which falls as particles compress (c rises) and
    # accelerate (impacts); summary.json's worst_dt_ratio = dt / the lowest bound met.
    steps = max(1, math.ceil(cfg["output_interval"] / (cfg["dt_margin"] * dt_max) - 1e-9))
    margin = SUPPORT_MARGIN * h
    L, H = cfg["tank.length"], cfg["tank.height"]
    scene = Scene(
        n_fluid=nf, n_total=nf + nw, dp=dp, h=h, dt=cfg["output_interval"] / steps,
        steps_per_frame=steps, n_frames=checks.frame_count(cfg),
        continuity=cfg["physics.continuity"], pressure=cfg["physics.pressure"],
        artificial_viscosity=cfg["physics.artificial_viscosity"],
        laminar_viscosity=cfg["physics.laminar_viscosity"] and (cfg["water.mu"] > 0 or cfg["has_sediment"]),
        xsph=cfg["physics.xsph"] and cfg["eps_xsph"] > 0,
        wall_pressure=cfg["wall.mirror_pressure"],
        sediment_law=cfg["sediment.law"] if cfg["has_sediment"] else None,
        gate=cfg["gate"],
        skin=cfg["neighbors.skin_over_dp"] * dp,
        capacity_multiplier=cfg["neighbors.capacity_multiplier"],
        origin=(-margin, -margin), box=(L + 2 * margin, H + margin + PARKING * h),
        cfl=cfg["cfl"], precision=cfg["precision"],
        density_diffusion=cfg["physics.density_diffusion"], integrator=cfg["integrator"],
        tank=(L, H), stop_after_excluded=cfg["stop_after_excluded"])
    return scene, particles, params_of(cfg, cfg["precision"])


SUPPORT_MARGIN = 2.0  # neighbour-search box = tank + one kernel support (2h) on every side
PARKING = 4.0  # ... and 4h above the tank: excluded particles are parked there (step.py)
