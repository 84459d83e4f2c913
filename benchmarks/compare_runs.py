"""Two runs of one case side by side: their sediment and free-surface profiles (the smooth column
integrals of sphjax.observe, every 0.05 m along the tank) at chosen times, the largest and the RMS
difference, and the two runs' summaries (steps, wall time, worst dt ratio, excluded).

    python benchmarks/compare_runs.py RUN_A RUN_B [--times 0.5 1.0] [--width 0.03]

RUN_A, RUN_B: output folders of `sphjax run` (run.h5, summary.json), e.g. the same case with
--set integrator='"predictor_corrector"' and with '"verlet"'. Prints JSON lines and a Markdown
table; asserts nothing.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from sphjax import case, io, observe, plot


def profiles(run, t, x, width, length):
    """(the frame's time, sediment and free-surface heights at x) of the frame nearest t."""
    nf, sed, vol = plot._sediment_arrays(run)
    k = plot._frame_at(run, t)
    pos = run["position"][k][:nf]
    here = np.isfinite(pos[:, 0])  # excluded particles read as NaN
    walls = (0.0, length)
    hs = observe.sediment_height(np.nan_to_num(pos), vol[k], sed & here, x, width, walls)
    hf = observe.free_surface_height(np.nan_to_num(pos), vol[k], here, x, width, walls)
    return float(run["time"][k]), np.asarray(hs), np.asarray(hf)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs=2)
    ap.add_argument("--times", type=float, nargs="+", default=[0.5, 1.0])
    ap.add_argument("--width", type=float, default=0.03, help="the column integral's bump, m")
    a = ap.parse_args()
    runs = [io.read_run(Path(r) / "run.h5") for r in a.runs]
    length = case.of_run(runs[0]["attrs"])["tank.length"]
    x = np.arange(0.05, length - 0.04, 0.05)
    for r, d in zip(a.runs, runs):
        s = json.loads((Path(r) / "summary.json").read_text())
        print(json.dumps(dict(run=r, overrides=d["attrs"].get("overrides", ""),
                              **{k: s.get(k) for k in ("steps", "wall_s", "worst_dt_ratio",
                                                       "excluded", "reallocations")})))
    print("| t (s) | sediment: max, RMS difference (m) | free surface: max, RMS difference (m) |")
    print("|---|---|---|")
    for t in a.times:
        (t0, s0, f0), (_, s1, f1) = (profiles(r, t, x, a.width, length) for r in runs)
        row = dict(t=t0, sediment_max_m=float(np.max(np.abs(s0 - s1))),
                   sediment_rms_m=float(np.sqrt(np.mean((s0 - s1) ** 2))),
                   surface_max_m=float(np.max(np.abs(f0 - f1))),
                   surface_rms_m=float(np.sqrt(np.mean((f0 - f1) ** 2))))
        print(json.dumps(row))
        print(f"| {t0:.2f} | {row['sediment_max_m']:.4f}, {row['sediment_rms_m']:.4f} | "
              f"{row['surface_max_m']:.4f}, {row['surface_rms_m']:.4f} |")


if __name__ == "__main__":
    main()
