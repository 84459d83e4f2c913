"""PySPH for benchmarks/peers.py: its own venv (pip install pysph), a driver script for its
stock dam_break_2d example at any dx in our tank, its loop time and its front from its output."""
from __future__ import annotations

import json
import re
import sys

import numpy as np

from peer_common import PEERS, PYSPH_DRIVER, PYSPH_VENV, log, serial_env, sh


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
