"""sphjax side by side with JAX-SPH and PySPH on the same 2D dam break, in one run.

    python benchmarks/peers.py [--repeats 3] [--t-end 0.15] [--front-budget 300]

Setup, shared by the three codes: a water column a = 1 m wide and 2a = 2 m high at the left wall
of a 6 m x 3 m tank (sphjax's dam_break case; the peers' stock tanks are 5.366 x 2 (JAX-SPH, for
a 2 x 1 column) and 4 x 4 (PySPH), changed here to 6 x 3 so that the front can run to T = 3.5
without meeting the far wall), g = 9.81, dx = 0.02 m (5,000 fluid particles), t_end = 0.15 s.

Each peer lives in its own virtual environment under /tmp/peers/ (created here if absent, reused
if present); none of their code is copied into this repository. JAX-SPH is installed from a
repository snapshot extracted to /tmp/jaxsph-src (from the git directory $JAXSPH_GIT_DIR if set,
else `git clone` of github.com/tumaer/jax-sph), PySPH from PyPI (`pip install pysph`).

Speed: the codes alternate, `--repeats` rounds, medians reported. Loop time excludes compilation
(sphjax: its own figure, which leaves out the first output chunk; JAX-SPH: its `time:` print,
stepping loop after the compile call; PySPH: solver.solve() after setup, its kernels are compiled
and cached by a warm-up run). particle-steps/s are given for fluid particles (the headline, as
sphjax's summary counts them) and for all particles (fluid + wall).

Front: each code run once to t = 0.79 s (T = 3.5) with output every 0.02 s, front = max x of the
fluid + dx/2 measured from the back of the initial column, Z = front / a, eq. 26 relative RMS
error against Martin & Moyce (1952) Table 2, simulated Z(T) interpolated to the table's T. A code
whose predicted run time (from its measured speed) exceeds --front-budget seconds is run only as
far as the budget allows, and its error is reported as partial, with sphjax's error over the same
T window beside it.

Prints JSON lines (one per measurement) and a final Markdown table. Asserts nothing about time.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PEERS = Path("/tmp/peers")
SPHJAX = Path(sys.executable).with_name("sphjax")
JAXSPH_VENV = PEERS / "venv-jaxsph"
PYSPH_VENV = PEERS / "venv-pysph"
JAXSPH_SRC = Path("/tmp/jaxsph-src")
JAXSPH_GIT = Path(os.environ.get("JAXSPH_GIT_DIR", "/nonexistent-jaxsph-git-dir"))
PYSPH_DRIVER = PEERS / "pysph_db_driver.py"
MM_CSV = ROOT / "sphjax/data/martin_moyce_1952/mm1952_n2eq2_a2.25in_front_table2.csv"

G = 9.81
A = 1.0                       # column width, m
H_COL = 2.0                   # column height, m
TANK = (6.0, 3.0)             # tank length, height, m (all three codes)
U_REF = math.sqrt(2 * G * H_COL)  # 6.26 m/s; c0 = 10 u_ref = 62.6 m/s in both peers
T_FRONT = 0.79


def log(**kw):
    print(json.dumps(kw), flush=True)


def sh(cmd, cwd=None, env=None, timeout=None):
    """Run a command, return (rc, combined output, wall s)."""
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=timeout)
        out, rc = p.stdout + p.stderr, p.returncode
    except subprocess.TimeoutExpired as e:
        out = (e.stdout or b"").decode(errors="replace") if isinstance(e.stdout, bytes) else (e.stdout or "")
        out, rc = out + f"\n[timeout after {timeout} s]", 124
    return rc, out, time.perf_counter() - t0


def load():
    return os.getloadavg()


def serial_env():
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    env.pop("VIRTUAL_ENV", None)
    return env


# --------------------------------------------------------------------------- installation
def ensure_jaxsph() -> str | None:
    """Venv with JAX-SPH (from the repository snapshot) and jax/jaxlib 0.10.1. Returns an error
    message or None."""
    py = JAXSPH_VENV / "bin/python"
    if not (JAXSPH_SRC / "main.py").exists():
        JAXSPH_SRC.mkdir(parents=True, exist_ok=True)
        if (JAXSPH_GIT / "HEAD").exists():
            log(step="jaxsph_extract", from_git_dir=str(JAXSPH_GIT), to=str(JAXSPH_SRC))
            rc = subprocess.call(f"git --git-dir={JAXSPH_GIT} archive HEAD | tar -x -C {JAXSPH_SRC}",
                                 shell=True)
        else:
            log(step="jaxsph_clone", to=str(JAXSPH_SRC))
            shutil.rmtree(JAXSPH_SRC)
            rc = subprocess.call(["git", "clone", "--depth", "1",
                                  "https://github.com/tumaer/jax-sph", str(JAXSPH_SRC)])
        if rc or not (JAXSPH_SRC / "main.py").exists():
            return "could not obtain the JAX-SPH repository snapshot"
    ok = py.exists() and sh([str(py), "-c", "import jax_sph, jax; assert jax.__version__ == '0.10.1'"])[0] == 0
    if ok:
        log(step="jaxsph_venv", status="reused", venv=str(JAXSPH_VENV))
        return None
    log(step="jaxsph_venv", status="creating", venv=str(JAXSPH_VENV))
    for cmd in ([sys.executable, "-m", "venv", str(JAXSPH_VENV)],
                [str(py), "-m", "pip", "install", "-q", str(JAXSPH_SRC)],
                [str(py), "-m", "pip", "install", "-q", "jax==0.10.1", "jaxlib==0.10.1"]):
        rc, out, wall = sh(cmd)
        log(step="jaxsph_install", cmd=" ".join(cmd[-3:]), rc=rc, wall_s=round(wall, 1))
        if rc:
            return "JAX-SPH install failed: " + out.strip().splitlines()[-1][-300:]
    return None


PYSPH_DRIVER_SRC = r'''
"""Driver for PySPH's dam_break_2d at any dx (written by sphjax/benchmarks/peers.py).

The stock example builds mass and h from module-level values for dx = 0.03; here m = rho dx^2 and
h = hdx dx, the column is 1/dx x 2/dx particles on a cell-centred grid (one dx from the wall
layer, as in the stock example, so the effective wall face is dx/2 in front of it) and the tank is
6 m x 3 m. Prints one JSON line: particle counts, steps, loop wall time of solver.solve().
"""
import json, sys, time
import numpy as np
from pysph.examples import dam_break_2d as db
from pysph.base.utils import get_particle_array
from pysph.tools.geometry import get_2d_tank

TANK_L, TANK_H = 6.0, 3.0


class DB(db.DamBreak2D):
    def create_particles(self):
        dx = self.dx
        h, m = self.hdx * dx, db.ro * dx * dx
        xt, yt = get_2d_tank(dx=dx, length=TANK_L, height=TANK_H,
                             base_center=[TANK_L / 2, 0], num_layers=4)
        nx, ny = int(round(db.fluid_column_width / dx)), int(round(db.fluid_column_height / dx))
        i, j = np.mgrid[0:nx, 0:ny]
        xf, yf = (i.ravel() + 1.0) * dx, (j.ravel() + 1.0) * dx
        fluid = get_particle_array(name="fluid", x=xf, y=yf, h=h, m=m, rho=db.ro)
        boundary = get_particle_array(name="boundary", x=xt, y=yt, h=h, m=m, rho=db.ro)
        self.scheme.setup_properties([fluid, boundary])
        self.kernel_corrections(fluid, boundary)
        return [fluid, boundary]


if __name__ == "__main__":
    app = DB()
    t0 = time.perf_counter()
    app.setup(sys.argv[1:])
    setup_s = time.perf_counter() - t0
    for pa in app.particles:      # the scheme must see this dx's h (not the module's dx = 0.03)
        assert abs(pa.h[0] - app.hdx * app.dx) < 1e-12 and abs(pa.m[0] - db.ro * app.dx**2) < 1e-9
    t0 = time.perf_counter()
    app.solver.solve(False)
    loop_s = time.perf_counter() - t0
    nf = app.particles[0].get_number_of_particles()
    nb = app.particles[1].get_number_of_particles()
    print("PEERS_JSON " + json.dumps(dict(n_fluid=nf, n_total=nf + nb, steps=app.solver.count,
                                         t=app.solver.t, dt_last=app.solver.dt,
                                         setup_s=setup_s, loop_s=loop_s,
                                         output_dir=app.output_dir)), flush=True)
'''


def ensure_pysph() -> str | None:
    py = PYSPH_VENV / "bin/python"
    PYSPH_DRIVER.write_text(PYSPH_DRIVER_SRC)
    if py.exists() and sh([str(py), "-c", "import pysph.examples.dam_break_2d"])[0] == 0:
        log(step="pysph_venv", status="reused", venv=str(PYSPH_VENV))
    else:
        log(step="pysph_venv", status="creating (pip install pysph builds from source, ~3 min)",
            venv=str(PYSPH_VENV))
        for cmd in ([sys.executable, "-m", "venv", str(PYSPH_VENV)],
                    [str(py), "-m", "pip", "install", "-q", "pysph"]):
            rc, out, wall = sh(cmd)
            log(step="pysph_install", cmd=" ".join(cmd[-2:]), rc=rc, wall_s=round(wall, 1))
            if rc:
                return "PySPH install failed: " + out.strip().splitlines()[-1][-300:]
    # warm-up: generates and compiles (and caches) the kernels, so timed runs exclude it
    r = run_pysph(0.001, 0.02, tag="warmup")
    log(step="pysph_warmup_compile", wall_s=r.get("wall_s"), setup_s=r.get("setup_s"),
        error=r.get("error"))
    return r.get("error")


# --------------------------------------------------------------------------- runs
def run_sphjax(t_end, dx, out, output_interval):
    shutil.rmtree(out, ignore_errors=True)
    cmd = [str(SPHJAX), "run", "dam_break", "--set", f"dp={dx}", "--set", f"t_end={t_end}",
           "--set", f"output_interval={output_interval}", "--out", str(out), "--quiet"]
    rc, txt, wall = sh(cmd, cwd=ROOT)
    if rc:
        return dict(error=f"sphjax rc={rc}: " + txt.strip()[-300:])
    s = json.loads((out / "summary.json").read_text())
    psps = s["particle_steps_per_s"]
    return dict(n_fluid=s["n_fluid"], n_total=s["n_total"], steps=s["steps"], dt=s["dt"],
                first_chunk_s=s["first_chunk_s"], wall_s=s["wall_s"], process_s=wall,
                loop_s=s["steps"] * s["n_fluid"] / psps,    # compile-free, extrapolated
                psps_fluid=psps, psps_all=psps * s["n_total"] / s["n_fluid"],
                mm_front_error_own=s.get("martin_moyce_front_error"), out=str(out))


def jaxsph_args(t_end, dx, write_every=None, data_path=None):
    args = ["config=cases/db.yaml", "gpu=-1", "dtype=float32", f"case.dx={dx}",
            f"solver.t_end={t_end * math.sqrt(G):.6f}",   # JAX-SPH db is in units g = 1, m
            "solver.dt=null",                              # CFL dt (stock 0.0003 is for H = 1)
            f"case.u_ref={math.sqrt(2 * H_COL):.6f}",     # sqrt(2 g H), g = 1 -> c0 = 20
            f"case.special.L={A}", f"case.special.H={H_COL}",
            f"case.special.L_wall={TANK[0]}", f"case.special.H_wall={TANK[1]}"]
    if write_every:
        args += ["io.write_type=[h5]", f"io.write_every={write_every}", f"io.data_path={data_path}"]
    else:
        args += ["io.write_type=[]", f"io.data_path={PEERS / 'jaxsph_nowrite'}"]
    return args


def run_jaxsph(t_end, dx, write_every=None, data_path=None, timeout=None):
    cmd = [str(JAXSPH_VENV / "bin/python"), "main.py"] + jaxsph_args(t_end, dx, write_every, data_path)
    rc, txt, wall = sh(cmd, cwd=JAXSPH_SRC, env=serial_env(), timeout=timeout)
    m_time = re.search(r"^time: ([\d.]+) s", txt, re.M)
    m_dt = re.search(r"^dt_final\s*:\s*([\d.eE+-]+)", txt, re.M)
    m_n = re.search(r"Total number of particles =\s*(\d+)", txt)
    m_seq = re.search(r"sequence_length: (\d+)", txt)
    if rc or not (m_time and m_dt and m_n):
        return dict(error=f"JAX-SPH rc={rc}: " + txt.strip()[-400:])
    dt_nd = float(m_dt.group(1))
    seq = int(m_seq.group(1)) if m_seq else int(t_end * math.sqrt(G) / dt_nd)
    steps = seq + 2                       # its loop runs sequence_length + 2 steps
    nf = int(round(A / dx)) * int(round(H_COL / dx))
    nt = int(m_n.group(1))
    loop = float(m_time.group(1))
    return dict(n_fluid=nf, n_total=nt, steps=steps, dt=dt_nd / math.sqrt(G), loop_s=loop,
                process_s=wall, psps_fluid=nf * steps / loop, psps_all=nt * steps / loop,
                reallocations=txt.count("Reallocate neighbors list"))


def run_pysph(t_end, dx, tag="speed", out_dir=None, pfreq=None, timeout=None):
    py = PYSPH_VENV / "bin/python"
    out_dir = out_dir or PEERS / f"pysph_{tag}"
    cmd = [str(py), str(PYSPH_DRIVER), "--dx", str(dx), "--tf", str(t_end), "-d", str(out_dir), "-q"]
    cmd += ["--pfreq", str(pfreq)] if pfreq else ["--disable-output"]
    rc, txt, wall = sh(cmd, cwd=PEERS, env=serial_env(), timeout=timeout)
    m = re.search(r"^PEERS_JSON (.*)$", txt, re.M)
    if rc or not m:
        return dict(error=f"PySPH rc={rc}: " + txt.strip()[-400:], wall_s=round(wall, 1))
    d = json.loads(m.group(1))
    d.update(process_s=wall, wall_s=round(wall, 1), dt=d["t"] / max(d["steps"], 1),  # mean dt
             psps_fluid=d["n_fluid"] * d["steps"] / d["loop_s"],
             psps_all=d["n_total"] * d["steps"] / d["loop_s"])
    return d


# --------------------------------------------------------------------------- fronts
def mm_table():
    from sphjax import data            # reads MM_CSV
    return data.martin_moyce_front()


def eq26_front(t, front, a=A, t_max=None):
    """eq. 26 relative RMS of Z = front / a vs Table 2 over the table's T <= the simulated end
    (or t_max). Returns (error, n points, T_max used)."""
    T_obs, Z_obs = mm_table()
    Ts = np.asarray(t) * math.sqrt(2 * G / a)
    Tend = Ts[-1] if t_max is None else min(Ts[-1], t_max * math.sqrt(2 * G / a))
    keep = (T_obs <= Tend + 1e-9) & (T_obs >= Ts[0])
    if not keep.any():
        return None, 0, float(Tend)
    Zs = np.interp(T_obs[keep], Ts, np.asarray(front) / a)
    return float(np.sqrt(np.mean(((Z_obs[keep] - Zs) / Z_obs[keep]) ** 2))), int(keep.sum()), float(Tend)


def front_sphjax(out):
    import h5py
    with h5py.File(Path(out) / "run.h5", "r") as f:
        nf, dp = int(f.attrs["n_fluid"]), float(f.attrs["dp"])
        pos, t = f["position"][:, :nf], f["time"][:]
    x = pos[:, :, 0].max(axis=1) + dp / 2          # sphjax's back wall face is x = 0
    return t, x, float(x[0])


def front_jaxsph(data_path, dx, dt):
    import h5py
    files = sorted(Path(data_path).glob("*/traj_*.h5"))
    t, xmax, x0 = [], [], None
    for fn in files:
        step = int(fn.stem.split("_")[1])
        with h5py.File(fn, "r") as f:
            r, tag = f["r"][:], f["tag"][:]
        xf = r[tag == 0, 0]
        if x0 is None:
            x0 = xf.min() - dx / 2
        t.append(step * dt)
        xmax.append(float(xf.max() + dx / 2 - x0))
    return np.array(t), np.array(xmax), (xmax[0] if xmax else None)


PYSPH_FRONT_SRC = r'''
import json, sys
import numpy as np
from pysph.solver.utils import get_files, iter_output
dx = float(sys.argv[2]); t, x = [], []; x0 = None
for sd, fl in iter_output(get_files(sys.argv[1]), "fluid"):
    xf = fl.get("x")
    if x0 is None:
        x0 = xf.min() - dx / 2
    t.append(float(sd["t"])); x.append(float(xf.max() + dx / 2 - x0))
print(json.dumps(dict(t=t, x=x)))
'''


def front_pysph(out_dir, dx):
    rc, txt, _ = sh([str(PYSPH_VENV / "bin/python"), "-c", PYSPH_FRONT_SRC, str(out_dir), str(dx)])
    if rc:
        raise RuntimeError(txt[-400:])
    d = json.loads(txt.strip().splitlines()[-1])
    o = np.argsort(d["t"])
    return np.array(d["t"])[o], np.array(d["x"])[o], d["x"][o[0]]


# --------------------------------------------------------------------------- main
def med(rs, k):
    v = [r[k] for r in rs if r.get(k) is not None]
    return float(np.median(v)) if v else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.15)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--front-budget", type=float, default=300.0,
                    help="max predicted seconds for one code's t = 0.79 s front run")
    ap.add_argument("--no-front", action="store_true")
    a = ap.parse_args()
    PEERS.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    log(step="start", host_cores=os.cpu_count(), loadavg=load(), uptime=sh(["uptime"])[1].strip(),
        dx=a.dx, t_end=a.t_end, repeats=a.repeats, tank_m=TANK, column_m=[A, H_COL])

    versions = {"sphjax": sh([str(SPHJAX.with_name("python")), "-c",
                              "import sphjax, jax; print(sphjax.__version__, 'jax', jax.__version__)"])[1].strip()}
    errors = {}
    e = ensure_jaxsph()
    if e:
        errors["JAX-SPH"] = e
        log(step="jaxsph_unavailable", error=e)
    else:
        commit = sh(["git", f"--git-dir={JAXSPH_GIT}", "rev-parse", "--short", "HEAD"])[1].strip() \
            if (JAXSPH_GIT / "HEAD").exists() else "?"
        versions["JAX-SPH"] = sh([str(JAXSPH_VENV / "bin/python"), "-c",
                                  "import importlib.metadata as m, jax; print(m.version('jax-sph'), 'jax', jax.__version__)"])[1].strip() + f" (git {commit})"
    e = ensure_pysph()
    if e:
        errors["PySPH"] = e
        log(step="pysph_unavailable", error=e)
    else:
        versions["PySPH"] = sh([str(PYSPH_VENV / "bin/python"), "-c",
                                "import pysph; print(pysph.__version__)"])[1].strip()
    log(step="versions", **versions)

    runners = {"sphjax": lambda: run_sphjax(a.t_end, a.dx, PEERS / "sphjax_run", 0.05),
               "JAX-SPH": lambda: run_jaxsph(a.t_end, a.dx),
               "PySPH": lambda: run_pysph(a.t_end, a.dx)}
    codes = [c for c in runners if c not in errors]
    results = {c: [] for c in codes}
    loads = []
    for rep in range(a.repeats):
        order = codes[rep % len(codes):] + codes[:rep % len(codes)]   # rotate the order
        for c in order:
            l0 = load()
            r = runners[c]()
            r.update(code=c, repeat=rep, loadavg_before=l0, loadavg_after=load())
            loads.append(l0[0])
            log(step="speed", **{k: (round(v, 6) if isinstance(v, float) else v) for k, v in r.items()})
            if "error" in r:
                errors.setdefault(c, r["error"])
            else:
                results[c].append(r)
    summary = {}
    for c, rs in results.items():
        if rs:
            summary[c] = {k: med(rs, k) for k in ("n_fluid", "n_total", "steps", "dt", "loop_s",
                                                  "psps_fluid", "psps_all")}
    ref = summary.get("sphjax")
    for c, s in summary.items():
        if ref:
            s["ratio_fluid"] = ref["psps_fluid"] / s["psps_fluid"]
            s["ratio_all"] = ref["psps_all"] / s["psps_all"]
        log(step="speed_median", code=c, **s)

    # ---------------------------------------------------------------- fronts to t = 0.79 s
    fronts = {}
    if not a.no_front:
        for c in codes:
            s = summary.get(c)
            if not s:
                continue
            steps_full = T_FRONT / s["dt"]
            pred = steps_full * s["n_fluid"] / s["psps_fluid"]
            t_run = T_FRONT if pred <= a.front_budget else \
                round(T_FRONT * a.front_budget / pred, 3)
            log(step="front_plan", code=c, predicted_loop_s_to_0p79=round(pred, 1), t_end=t_run)
            t0 = time.perf_counter()
            try:
                if c == "sphjax":
                    out = PEERS / "sphjax_front"
                    r = run_sphjax(t_run, a.dx, out, 0.02)
                    if "error" in r:
                        raise RuntimeError(r["error"])
                    t, x, a0 = front_sphjax(out)
                    own = r["mm_front_error_own"]
                elif c == "JAX-SPH":
                    dp = PEERS / "jaxsph_front"
                    shutil.rmtree(dp, ignore_errors=True)
                    we = max(1, int(round(0.02 / s["dt"])))
                    r = run_jaxsph(t_run, a.dx, write_every=we, data_path=dp,
                                   timeout=int(3 * a.front_budget + 120))
                    if "error" in r:
                        raise RuntimeError(r["error"])
                    t, x, a0 = front_jaxsph(dp, a.dx, r["dt"])
                    own = None
                else:
                    od = PEERS / "pysph_front"
                    shutil.rmtree(od, ignore_errors=True)
                    pf = max(1, int(round(0.02 / s["dt"])))
                    r = run_pysph(t_run, a.dx, out_dir=od, pfreq=pf, timeout=int(3 * a.front_budget + 120))
                    t, x, a0 = front_pysph(od, a.dx)   # files written before any crash count
                    if "error" in r:
                        log(step="front_crash", code=c, error=r["error"][-200:], last_output_t=float(t[-1]))
                        if len(t) < 2:
                            raise RuntimeError(r["error"])
                        t_run = float(t[-1])           # partial: up to the crash
                    own = None
                err, n, Tend = eq26_front(t, x, a=a0)
                fronts[c] = dict(error=err, n_points=n, T_end=Tend, t_end=float(t[-1]),
                                 a_initial_front=float(a0), crashed="error" in r, partial=t_run < T_FRONT - 1e-9,
                                 own_summary_error=own, wall_s=time.perf_counter() - t0,
                                 t=t.tolist(), x=x.tolist())
                log(step="front", code=c, **{k: v for k, v in fronts[c].items() if k not in ("t", "x")})
            except Exception as ex:   # report and go on with the others
                fronts[c] = dict(error=None, note=f"front run failed: {ex}"[:400])
                log(step="front", code=c, failed=str(ex)[:400])
        # sphjax over the same T window as any partial peer
        sj = fronts.get("sphjax")
        if sj and sj.get("t"):
            for c, f in fronts.items():
                if c != "sphjax" and f.get("partial") and f.get("error") is not None:
                    e2, n2, _ = eq26_front(np.array(sj["t"]), np.array(sj["x"]), a=sj["a_initial_front"],
                                           t_max=f["t_end"])
                    f["sphjax_same_window"] = e2
                    log(step="front_window", code=c, T_end=f["T_end"], n_points=n2,
                        peer_error=f["error"], sphjax_error_same_window=e2)

    # ---------------------------------------------------------------- table
    l_end = load()
    total = time.perf_counter() - t_start
    log(step="done", total_s=round(total, 1), loadavg_end=l_end,
        median_1min_load_during_speed=float(np.median(loads)) if loads else None, errors=errors)
    print()
    print(f"2D dam break, 1 m x 2 m column, 6 m x 3 m tank, dx = {a.dx} m, t_end = {a.t_end} s, "
          f"median of {a.repeats} alternating runs; 1-min load average during the speed runs "
          f"{np.median(loads):.2f} (min {min(loads):.2f}, max {max(loads):.2f}) on {os.cpu_count()} cores; "
          f"particle-steps/s: fluid particles (all particles in brackets).")
    print()
    print("| code | version | particles (fluid / total) | steps | dt (s) | loop time (s) | "
          "particle-steps/s | ratio sphjax/peer | front error (%) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in runners:
        s, f = summary.get(c), fronts.get(c, {})
        if not s:
            print(f"| {c} | {versions.get(c, '-')} | - | - | - | - | failed: {errors.get(c, '?')[:80]} | - | - |")
            continue
        ratio = "1" if c == "sphjax" else f"{s['ratio_fluid']:.2f} ({s['ratio_all']:.2f})"
        if f.get("error") is None:
            fe = f.get("note", "not run")
        else:
            fe = f"{100 * f['error']:.2f}"
            if f.get("partial"):
                fe += (f" ({'crashed, ' if f.get('crashed') else ''}partial: t <= {f['t_end']:.2f} s, T <= {f['T_end']:.2f}, {f['n_points']} pts; "
                       f"sphjax same window {100 * f['sphjax_same_window']:.2f})"
                       if f.get("sphjax_same_window") is not None else " (partial)")
            else:
                fe += f" ({f['n_points']} pts)"
        print(f"| {c} | {versions.get(c, '-')} | {s['n_fluid']:.0f} / {s['n_total']:.0f} | "
              f"{s['steps']:.0f} | {s['dt']:.3g} | {s['loop_s']:.1f} | "
              f"{s['psps_fluid']:.3g} ({s['psps_all']:.3g}) | {ratio} | {fe} |")
    print()
    print(f"total {total / 60:.1f} min; load average at end {l_end[0]:.2f} {l_end[1]:.2f} {l_end[2]:.2f}")


if __name__ == "__main__":
    main()
