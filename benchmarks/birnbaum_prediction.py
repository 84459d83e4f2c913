"""A prediction, not only a fit: run Birnbaum's suspension dam break to 25 s with rheologies
fitted on the first 5 s, and score the front on the held-out 5-25 s part of the data.

    python benchmarks/birnbaum_prediction.py --fitted K,n,tau_y [--dp 0.0084] [--out runs/bp]

Rows: the hand-picked case values (10, 1, 0.05), the authors' depth-averaged inversion
(Birnbaum et al. 2021: 15.6, 1.04, 0.100) and the fitted values given. Each row is one
`sphjax run birnbaum --set t_end=25 ...` (mu_max 100 Pa s, as the fit's default cap); eq. 26
of the front against the data on t <= 5 s (fitted part) and 5 s < t <= 25 s (held out).
Prints JSON lines and a Markdown table; asserts nothing.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from sphjax import data, io


def front_errors(run_dir):
    run = io.read_run(Path(run_dir) / "run.h5")
    nf = int(run["attrs"]["n_fluid"])
    dp = float(run["attrs"]["dp"])
    x = np.array([np.nanmax(p[:nf, 0]) + 0.5 * dp for p in run["position"]])
    t_obs, x_obs = data.birnbaum_front()
    out = {}
    for label, keep in (("fit_0_5s", t_obs <= 5.0 + 1e-9), ("held_out_5_25s", t_obs > 5.0 + 1e-9)):
        e = data.front_error(t_obs[keep], x_obs[keep], run["time"], x)
        out[label], out[f"{label}_points"] = e["error"], [e["n"], int(keep.sum())]  # used, all
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fitted", required=True, help="K,n,tau_y of the fit")
    ap.add_argument("--dp", type=float, default=0.0084)
    ap.add_argument("--out", default="runs/birnbaum_prediction")
    a = ap.parse_args()
    rows = [("hand-picked (case)", (10.0, 1.0, 0.05)), ("Birnbaum et al. 2021", (15.6, 1.04, 0.100)),
            ("fitted on 0-5 s", tuple(float(v) for v in a.fitted.split(",")))]
    table = []
    for i, (label, (K, n, tau)) in enumerate(rows):
        out = Path(a.out) / f"row{i}"
        cmd = ["sphjax", "run", "birnbaum", "--quiet", "--out", str(out), "--set", f"dp={a.dp}",
               "--set", "t_end=25", "--set", "sediment.mu_max=100", "--set", f"sediment.K={K}",
               "--set", f"sediment.n={n}", "--set", f"sediment.tau_B={tau}"]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        row = dict(values=label, K=K, n=n, tau_y=tau, **front_errors(out), command=" ".join(cmd))
        print(json.dumps(row), flush=True)
        table.append(row)
    print("\n| rheology (K, n, tau_y) | eq. 26, 0-5 s (fitted part) | eq. 26, 5-25 s (held out) |")
    print("|---|---|---|")
    for r in table:
        cells = []
        for key in ("fit_0_5s", "held_out_5_25s"):   # a run that ended early scores fewer points
            used, total = r[f"{key}_points"]
            cells.append(f"{100 * r[key]:.2f} %" + ("" if used == total else
                                                    f" ({used} of {total} points)"))
        print(f"| {r['values']} ({r['K']:.4g}, {r['n']:.3g}, {r['tau_y']:.3g}) | "
              + " | ".join(cells) + " |")


if __name__ == "__main__":
    sys.exit(main())
