"""Density diffusion (none, molteni, fourtakas) x integrator (predictor_corrector, verlet) on the
shipped cases (issue 14 item 1): one run per combination through `sphjax run`, read back from
run.h5 and summary.json.

    python benchmarks/density_diffusion.py [--parts still two_phase lobovsky lobovsky_fine
                                            dam_break lab] [--integrators predictor_corrector verlet]
                                           [--diffusions none molteni fourtakas]
                                           [--fine fourtakas:verlet none:verlet] [--reuse]
                                           [--set KEY=VALUE ...]
                                           [--out runs/density_diffusion]

Figures per case (rho0 = 1000 kg/m^3, g = 9.81 m/s^2):
- still_tank (shipped dp 0.02, t_end 2 s, water depth H = 0.5 m; frames every 0.01 s, so that
  the column's acoustic period 4 H / c0 = 62 ms is sampled, not aliased): pressure noise = std over the
  frames of the last 0.5 s and over the fluid particles of p - rho0 g (H - y), Pa, all particles
  and without the top two rows (y > H - 2 dp); the floor row (y < dp) and the two wall columns
  (x < dp, x > L - dp): mean p / mean rho0 g (H - y) - 1 over the same frames (the error of the
  load on that face).
- still_tank_two_phase (shipped dp 0.01, 2 s): interface drift = max over frames of |top
  sediment particle's y - its y at t = 0|, mm (as benchmarks/still_tank_dp.py).
- dam_break_lobovsky (dp 0.01 and 0.005, 1.5 s): P1 (3 mm above the floor on the right wall):
  peak and noise = std over 0.8-1.5 s of P1 minus its centred 20 ms running mean, both in
  rho g H (H = 0.3 m); the experiment's peak is ~3 rho g H. The same for the case's point
  reading P1_point where the case has it.
- dam_break (Martin & Moyce, dp 0.04, shipped t_end): summary.json's front error at the fixed
  start lag, residual-height error (Table 6) and the raw front error.
- lab_gate (dp 0.02, t_end 0.4): eq. 26 error of the sediment height at x = 0.05 and 0.14 m
  against a reference run at dp 0.01 with density_diffusion none and predictor_corrector (the
  smooth column integral of benchmarks/pareto_lab.py, half-width 0.04 m).
Every row: finished or the run's stop message, excluded particles, worst_dt_ratio, the wall time
of the whole command (imports and compilation included) and summary.json's particle-steps/s
(after the first frame). Timings on a shared machine are noisy. Prints one JSON line per run and
one Markdown table; asserts nothing. --reuse reads finished runs' directories instead of running
them again.
"""
import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from _common import emit, print_rows

from sphjax import Phase, io, observe

RHO0, G = 1000.0, 9.81
DIFFUSIONS = ("none", "molteni", "fourtakas")
LAB_STATIONS, LAB_WIDTH = (0.05, 0.14), 0.04


def sphjax_run(case_name, sets, out: Path, reuse: bool) -> dict:
    """`sphjax run case --set ... --out out --quiet`; returns summary.json (or {}), the status,
    the command's wall time and the run file. A finished run in `out` is read when `reuse`."""
    exe = shutil.which("sphjax") or "sphjax"
    cmd = [exe, "run", case_name, *sum((["--set", s] for s in sets), []), "--out", str(out), "--quiet"]
    done = out / "done.json"
    if reuse and done.exists():
        rec = json.loads(done.read_text())
        if rec["command"] == " ".join(["sphjax", *cmd[1:]]):
            return rec
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    status = "finished" if p.returncode == 0 else (lines[-1] if lines else f"exit {p.returncode}")
    rec = dict(command=" ".join(["sphjax", *cmd[1:]]), returncode=p.returncode, status=status,
               command_wall_s=wall, summary=summary)
    out.mkdir(parents=True, exist_ok=True)
    done.write_text(json.dumps(rec))
    return rec


def base_row(case_name, dp, diffusion, integrator, rec) -> dict:
    s = rec["summary"]
    return dict(case=case_name, dp=dp, diffusion=diffusion, integrator=integrator,
                status=rec["status"], excluded=s.get("excluded"), worst_dt_ratio=s.get("worst_dt_ratio"),
                steps=s.get("steps"), n_fluid=s.get("n_fluid"), command_wall_s=rec["command_wall_s"],
                run_wall_s=s.get("wall_s"), particle_steps_per_s=s.get("particle_steps_per_s"),
                command=rec["command"])


def still_tank_figures(run, *, depth, length, dp, last=0.5) -> dict:
    """Pressure noise (Pa) and the floor / wall load errors over the frames of the last `last` s."""
    nf = int(run["attrs"]["n_fluid"])
    keep = run["time"] >= run["time"][-1] - last - 1e-9
    pos, p = run["position"][keep, :nf], run["pressure"][keep, :nf]
    x, y = pos[..., 0], pos[..., 1]
    ok = np.isfinite(x)
    p_hyd = RHO0 * G * (depth - y)
    dev = p - p_hyd
    below_top = ok & (y < depth - 2 * dp)
    floor = ok & (y < dp)
    walls = ok & ((x < dp) | (x > length - dp))
    return dict(p_noise_Pa=float(np.std(dev[ok])), p_noise_below_top2_Pa=float(np.std(dev[below_top])),
                floor_error=float(np.mean(p[floor]) / np.mean(p_hyd[floor]) - 1.0),
                wall_error=float(np.mean(p[walls]) / np.mean(p_hyd[walls]) - 1.0),
                frames=int(keep.sum()), p_ref_Pa=RHO0 * G * depth)


def interface_drift_mm(run) -> float:
    nf = int(run["attrs"]["n_fluid"])
    sed = run["phase"][:nf] == Phase.SEDIMENT
    top = np.nanmax(run["position"][:, :nf][:, sed, 1], axis=1)
    return float(1e3 * np.max(np.abs(top - top[0])))


def running_mean(s, n: int):
    """Centred running mean over n samples (the ends, within n/2 of either end, are biased)."""
    return np.convolve(s, np.ones(n) / n, mode="same")


def probe_figures(run, name="P1", *, height=0.3, window=0.02, t_from=0.8, t_to=1.5,
                  sensor_window=0.001) -> dict:
    """Peak of a pressure probe (the largest single sample, and the largest `sensor_window` s
    running mean, a sensor's response time), and its noise (std of probe - centred `window` s
    running mean over [t_from, t_to]), all in rho g H."""
    pr = run["probes"]
    t, s = pr["time"], pr["series"][name] / (RHO0 * G * height)
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(window / dt)))
    idx = np.arange(len(t))
    inner = (t >= t_from) & (t <= t_to) & (idx >= n // 2) & (idx < len(t) - n // 2)
    noise = np.std((s - running_mean(s, n))[inner]) if inner.any() else float("nan")
    return dict(P1_peak_rhogH=float(np.max(s)), P1_peak_t=float(t[np.argmax(s)]),
                P1_peak_1ms_rhogH=float(np.max(running_mean(s, max(1, int(round(sensor_window / dt)))))),
                P1_noise_rhogH=float(noise), t_last=float(t[-1]))


def lab_heights(run) -> tuple[np.ndarray, np.ndarray]:
    """Frame times (s) and the smooth sediment height at LAB_STATIONS (F, 2), m."""
    nf = int(run["attrs"]["n_fluid"])
    sed = jnp.asarray(run["phase"][:nf] == Phase.SEDIMENT)
    mass = jnp.asarray(run["mass"][:nf])
    x0 = jnp.asarray(LAB_STATIONS, mass.dtype)
    h = [np.asarray(observe.sediment_height(jnp.asarray(pos[:nf]), mass / jnp.asarray(rho[:nf]), sed,
                                            x0, LAB_WIDTH))
         for pos, rho in zip(run["position"], run["density"])]
    return run["time"], np.array(h)


def read(out: Path, rec):
    return io.read_run(out / "run.h5") if (out / "run.h5").exists() else None


def combos(integrators, diffusions=DIFFUSIONS):
    return [(d, i) for i in integrators for d in diffusions]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", nargs="+", default=["still", "two_phase", "dam_break", "lab", "lobovsky",
                                                   "lobovsky_fine"])
    ap.add_argument("--integrators", nargs="+", default=["predictor_corrector", "verlet"])
    ap.add_argument("--diffusions", nargs="+", default=list(DIFFUSIONS), choices=DIFFUSIONS)
    ap.add_argument("--fine", nargs="+", default=["fourtakas:verlet", "none:verlet"],
                    help="diffusion:integrator pairs for the dp 0.005 Lobovsky runs")
    ap.add_argument("--reuse", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="one more override for every run (e.g. h_over_dp=1.3); its runs go to "
                         "directories of their own")
    ap.add_argument("--out", default="runs/density_diffusion")
    a = ap.parse_args()
    root = Path(a.out)
    rows = []
    suffix = "".join("_" + "".join(c if c.isalnum() else "-" for c in kv) for kv in a.set)

    def out_dir(tag, diff, integ):
        return root / f"{tag}_{diff}_{integ}{suffix}"

    def go(case_name, dp, diff, integ, extra, tag):
        sets = [f"dp={dp}", f"physics.density_diffusion={diff}", f"integrator={integ}", *extra,
                *a.set]
        out = out_dir(tag, diff, integ)
        rec = sphjax_run(case_name, sets, out, a.reuse)
        ran = float(next(x.split("=", 1)[1] for x in reversed(sets) if x.startswith("dp=")))
        return base_row(case_name, ran, diff, integ, rec), read(out, rec)  # the dp it ran (--set)

    def add(row, text):
        row["results"] = text
        rows.append(row)
        emit(row)

    if "still" in a.parts:
        for diff, integ in combos(a.integrators, a.diffusions):
            row, run = go("still_tank", 0.02, diff, integ, ["t_end=2.0", "output_interval=0.01"], "still")
            if run is not None and len(run["time"]) > 1:
                row.update(still_tank_figures(run, depth=0.5, length=0.5, dp=row["dp"]))
                add(row, f"p noise {row['p_noise_Pa']:.0f} Pa ({row['p_noise_below_top2_Pa']:.0f} without "
                         f"top 2 rows); floor {100 * row['floor_error']:+.2f} %, walls "
                         f"{100 * row['wall_error']:+.2f} %")
            else:
                add(row, "")
    if "two_phase" in a.parts:
        for diff, integ in combos(a.integrators, a.diffusions):
            row, run = go("still_tank_two_phase", 0.01, diff, integ, ["t_end=2.0"], "two_phase")
            if run is not None and len(run["time"]) > 1:
                row["interface_drift_mm"] = interface_drift_mm(run)
                add(row, f"interface drift {row['interface_drift_mm']:.1f} mm")
            else:
                add(row, "")
    if "dam_break" in a.parts:
        for diff, integ in combos(a.integrators, a.diffusions):
            # at the paper's cfl 0.25 (the case ships 0.4, which needs diffusion)
            row, _ = go("dam_break", 0.04, diff, integ, ["cfl=0.25"], "dam_break")
            s = json.loads((out_dir("dam_break", diff, integ) / "done.json").read_text())["summary"]
            if "martin_moyce_front_error" in s:
                row.update({k: s[k] for k in ("martin_moyce_front_error", "martin_moyce_height_error",
                                              "martin_moyce_front_error_raw")})
                add(row, f"front {100 * s['martin_moyce_front_error']:.1f} % (raw "
                         f"{100 * s['martin_moyce_front_error_raw']:.1f} %), Table 6 height "
                         f"{100 * s['martin_moyce_height_error']:.1f} %")
            else:
                add(row, "")
    if "lab" in a.parts:
        ref_row, ref_run = go("lab_gate", 0.01, "none", "predictor_corrector", ["t_end=0.4"], "lab_ref")
        add(ref_row, "reference")
        t_ref, h_ref = lab_heights(ref_run)
        for diff, integ in combos(a.integrators, a.diffusions):
            row, run = go("lab_gate", 0.02, diff, integ, ["t_end=0.4"], "lab")
            if run is not None and len(run["time"]) > 1:
                t, h = lab_heights(run)
                n = min(len(t), len(t_ref))
                assert np.allclose(t[:n], t_ref[:n], atol=1e-4), "frames at different times"  # float32 clocks
                for i, x in enumerate(LAB_STATIONS):
                    row[f"error_x{x}"] = float(observe.relative_rms(h_ref[1:n, i], h[1:n, i]))
                add(row, f"sediment height vs dp 0.01 ref: x = 0.05 m {100 * row['error_x0.05']:.1f} %, "
                         f"x = 0.14 m {100 * row['error_x0.14']:.1f} %")
            else:
                add(row, "")
    lob = [(0.01, d, i, "lobovsky") for d, i in combos(a.integrators, a.diffusions)] if "lobovsky" in a.parts else []
    if "lobovsky_fine" in a.parts:
        lob += [(0.005, *pair.split(":"), "lobovsky_fine") for pair in a.fine]
    for dp, diff, integ, tag in lob:
        row, run = go("dam_break_lobovsky", dp, diff, integ, ["t_end=1.5"], tag)
        if run is not None and "probes" in run and len(run["probes"]["time"]) > 1:
            row.update(probe_figures(run))
            point = ""
            if "P1_point" in run["probes"]["series"]:   # the case's point reading beside P1
                row["P1_point"] = probe_figures(run, "P1_point")
                point = (f"; P1_point peak {row['P1_point']['P1_peak_rhogH']:.2f}, "
                         f"noise {row['P1_point']['P1_noise_rhogH']:.3f}")
            add(row, f"P1 peak {row['P1_peak_rhogH']:.2f} rho g H at {row['P1_peak_t']:.3f} s "
                     f"(1 ms mean: {row['P1_peak_1ms_rhogH']:.2f}), "
                     f"noise {row['P1_noise_rhogH']:.3f} rho g H{point}")
        else:
            add(row, "")

    def num(key, fmt):
        return lambda r: "" if r.get(key) is None else format(r[key], fmt)

    print_rows(rows, [("case", lambda r: r["case"]), ("dp (m)", lambda r: str(r["dp"])),
                      ("diffusion", lambda r: r["diffusion"]), ("integrator", lambda r: r["integrator"]),
                      ("status", lambda r: r["status"].split("):")[0] + ")" if "):" in r["status"]
                       else r["status"]),
                      ("excluded", lambda r: "-" if r["excluded"] is None else str(r["excluded"])),
                      ("worst dt ratio", num("worst_dt_ratio", ".3f")), ("results", lambda r: r["results"]),
                      ("wall (s)", num("command_wall_s", ".0f")),
                      ("particle-steps/s", num("particle_steps_per_s", ".3g"))])


if __name__ == "__main__":
    sys.exit(main())
