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
import os
import shutil
import time
from pathlib import Path

import numpy as np

from peer_common import (A, H_COL, JAXSPH_GIT, JAXSPH_VENV, PEERS, PYSPH_VENV, ROOT, SPHJAX, TANK,
                         T_FRONT, eq26_front, load, log, med, sh)
from peer_jaxsph import ensure_jaxsph, front_jaxsph, run_jaxsph
from peer_pysph import ensure_pysph, front_pysph, run_pysph


SPHJAX_MODES = {"sphjax": ['integrator="predictor_corrector"', 'physics.density_diffusion="none"',
                           "cfl=0.25"],
                "sphjax-verlet": ['integrator="verlet"', 'physics.density_diffusion="none"', "cfl=0.25"],
                "sphjax-shipped": []}   # the case as shipped: Verlet + Fourtakas at its cfl
# (A "cfl=0.5" Verlet mode without diffusion was tried on 2026-12-17: it blows up at dp 0.02,
# step 266, t = 0.051 s; with Fourtakas it runs to T = 3.5 at cfl 0.5 with unchanged errors:
# BENCHMARKS.md, "The step size each scheme stands".)


def run_sphjax(t_end, dx, out, output_interval, *extra):
    shutil.rmtree(out, ignore_errors=True)
    cmd = [str(SPHJAX), "run", "dam_break", "--set", f"dp={dx}", "--set", f"t_end={t_end}",
           "--set", f"output_interval={output_interval}", "--out", str(out), "--quiet"]
    for item in extra:
        cmd += ["--set", item]
    rc, txt, wall = sh(cmd, cwd=ROOT)
    if rc:
        return dict(error=f"sphjax rc={rc}: " + txt.strip()[-300:])
    s = json.loads((out / "summary.json").read_text())
    psps = s["particle_steps_per_s"]
    return dict(n_fluid=s["n_fluid"], n_total=s["n_total"], steps=s["steps"], dt=s["dt"],
                first_chunk_s=s["first_chunk_s"], wall_s=s["wall_s"], process_s=wall,
                loop_s=s["steps"] * s["n_fluid"] / psps,    # compile-free, extrapolated
                psps_fluid=psps, psps_all=psps * s["n_total"] / s["n_fluid"],
                mm_front_error_own=s.get("martin_moyce_front_error_raw"), out=str(out))


def front_sphjax(out):
    import h5py
    with h5py.File(Path(out) / "run.h5", "r") as f:
        nf, dp = int(f.attrs["n_fluid"]), float(f.attrs["dp"])
        pos, t = f["position"][:, :nf], f["time"][:]
    x = pos[:, :, 0].max(axis=1) + dp / 2          # sphjax's back wall face is x = 0
    return t, x, float(x[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.15)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--front-budget", type=float, default=300.0,
                    help="max predicted seconds for one code's t = 0.79 s front run")
    ap.add_argument("--no-front", action="store_true")
    ap.add_argument("--codes", default="sphjax,sphjax-verlet,sphjax-shipped,JAX-SPH,PySPH",
                    help="comma-separated subset of the codes to run")
    a = ap.parse_args()
    wanted = a.codes.split(",")
    PEERS.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    log(step="start", host_cores=os.cpu_count(), loadavg=load(), uptime=sh(["uptime"])[1].strip(),
        dx=a.dx, t_end=a.t_end, repeats=a.repeats, tank_m=TANK, column_m=[A, H_COL])

    versions = {"sphjax": sh([str(SPHJAX.with_name("python")), "-c",
                              "import sphjax, jax; print(sphjax.__version__, 'jax', jax.__version__)"])[1].strip()}
    errors = {}
    e = ensure_jaxsph() if "JAX-SPH" in wanted else "not asked for (--codes)"
    if e:
        errors["JAX-SPH"] = e
        log(step="jaxsph_unavailable", error=e)
    else:
        commit = sh(["git", f"--git-dir={JAXSPH_GIT}", "rev-parse", "--short", "HEAD"])[1].strip() \
            if (JAXSPH_GIT / "HEAD").exists() else "?"
        versions["JAX-SPH"] = sh([str(JAXSPH_VENV / "bin/python"), "-c",
                                  "import importlib.metadata as m, jax; print(m.version('jax-sph'), 'jax', jax.__version__)"])[1].strip() + f" (git {commit})"
    e = ensure_pysph() if "PySPH" in wanted else "not asked for (--codes)"
    if e:
        errors["PySPH"] = e
        log(step="pysph_unavailable", error=e)
    else:
        versions["PySPH"] = sh([str(PYSPH_VENV / "bin/python"), "-c",
                                "import pysph; print(pysph.__version__)"])[1].strip()
    log(step="versions", **versions)

    # sphjax: the paper's predictor-corrector without density diffusion at the paper's cfl 0.25;
    # sphjax-verlet: the same physics with the one-evaluation step; sphjax-shipped: the case as
    # shipped (Verlet + Fourtakas at the case's cfl)
    runners = {mode: (lambda mode=mode: run_sphjax(
        a.t_end, a.dx, PEERS / (mode.replace("-", "_") + "_run"),
        min(0.05, a.t_end / 2), *SPHJAX_MODES[mode])) for mode in SPHJAX_MODES}
    runners.update({"JAX-SPH": lambda: run_jaxsph(a.t_end, a.dx),
                    "PySPH": lambda: run_pysph(a.t_end, a.dx)})
    codes = [c for c in runners if c not in errors and c in wanted]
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
                if c.startswith("sphjax"):
                    out = PEERS / f"{c}_front"
                    r = run_sphjax(t_run, a.dx, out, 0.02, *SPHJAX_MODES[c])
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
            why = ("not asked for (--codes)" if c not in wanted
                   else "failed: " + errors.get(c, "?"))[:88]
            print(f"| {c} | {versions.get(c, '-')} | - | - | - | - | {why} | - | - |")
            continue
        ratio = "1" if c == "sphjax" else (f"{s['ratio_fluid']:.2f} ({s['ratio_all']:.2f})"
                                           if "ratio_fluid" in s else "-")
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
