"""What benchmarks/peers.py and its two peer modules share: the common setup (tank, column,
g), subprocess and logging helpers, and the eq. 26 front error against Martin & Moyce Table 2."""
from __future__ import annotations

import json
import math
import os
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


def med(rs, k):
    v = [r[k] for r in rs if r.get(k) is not None]
    return float(np.median(v)) if v else None
