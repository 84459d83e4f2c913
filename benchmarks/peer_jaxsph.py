"""JAX-SPH for benchmarks/peers.py: its own venv (installed from a repository snapshot), its
dam-break case at our geometry, its loop time and its front from the h5 trajectory files."""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from peer_common import A, G, H_COL, JAXSPH_GIT, JAXSPH_SRC, JAXSPH_VENV, PEERS, TANK, log, \
    serial_env, sh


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
