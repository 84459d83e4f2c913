"""Run time against error: the dam break at several resolutions, eq. 26 front and residual-height
errors against Martin & Moyce Tables 2 and 6 versus wall time, with a PNG.

    python benchmarks/pareto.py [--dp 0.1 0.05 0.04 0.025 0.02] [--cfl 0.25] [--set KEY=VALUE ...]
                                [--out runs/pareto]

--cfl sweeps the step (dt = dt_margin x cfl x the eq. 19-21 bound): every dp at every cfl, so a
scheme's usable step is read from its errors and from whether the run finishes (a run that stops
unstable is a row with its time); --set applies case overrides to every run (e.g. the
integrator).

Prints JSON lines and a Markdown table; asserts nothing.
"""
import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sphjax import case, cli  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, nargs="+", default=[0.1, 0.05, 0.04, 0.025, 0.02])
    ap.add_argument("--cfl", type=float, nargs="+", default=[None])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", default="runs/pareto")
    a = ap.parse_args()
    rows = []
    for dp, cfl in [(dp, cfl) for dp in a.dp for cfl in a.cfl]:
        out = Path(a.out) / (f"dp{dp}" + (f"_cfl{cfl}" if cfl else ""))
        out.mkdir(parents=True, exist_ok=True)
        sets = [f"dp={dp}", "plot.times=[0.4]", *a.set] + ([f"cfl={cfl}"] if cfl else [])
        try:
            s = cli.run_case(case.load("dam_break", sets), out, progress=False)
        except SystemExit:   # unstable: run_case printed the step, time and particle
            print(json.dumps(dict(dp=dp, cfl=cfl, unstable=True)), flush=True)
            continue
        row = dict(dp=dp, cfl=cfl, worst_dt_ratio=s["worst_dt_ratio"], excluded=s["excluded"],
                   n_fluid=s["n_fluid"], n_total=s["n_total"], steps=s["steps"],
                   wall_s=s["wall_s"], particle_steps_per_s=s["particle_steps_per_s"],
                   front_error=s["martin_moyce_front_error_raw"],
                   front_error_lag=s["martin_moyce_front_error"],   # Table 2 shifted by dT = 0.25
                   height_error=s["martin_moyce_height_error"],
                   front_error_shifted=s["martin_moyce_front_error_shifted"])
        rows.append(row)
        print(json.dumps(row), flush=True)
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    w = [r["wall_s"] for r in rows]
    ax.loglog(w, [100 * r["front_error"] for r in rows], "o-", label="front vs Table 2")
    ax.loglog(w, [100 * r["height_error"] for r in rows], "s-", label="residual height vs Table 6")
    ax.loglog(w, [100 * r["front_error_lag"] for r in rows], "v-",
              label="front vs Table 2 shifted by dT = 0.25")
    ax.loglog(w, [100 * r["front_error_shifted"] for r in rows], "^--", label="front, best delay")
    for r in rows:
        label = f"dp {r['dp']}" + (f", cfl {r['cfl']}" if r["cfl"] else "")
        ax.annotate(label, (r["wall_s"], 100 * r["front_error"]), fontsize=7)
    ax.set(xlabel="wall time (s)", ylabel="eq. 26 error (%)", title="dam break: run time vs error")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.savefig(Path(a.out) / "pareto.png", dpi=120)
    print("\n| dp (m) | cfl | worst dt ratio | excluded | fluid particles | steps | wall (s) | "
          "particle-steps/s | front | residual height | front, shifted by dT = 0.25 | front, best delay |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['dp']} | {r['cfl'] or 'case'} | {r['worst_dt_ratio']:.3f} | {r['excluded']} | "
              f"{r['n_fluid']} | {r['steps']} | {r['wall_s']:.1f} | "
              f"{r['particle_steps_per_s']:.3g} | {100 * r['front_error']:.1f} % | "
              f"{100 * r['height_error']:.1f} % | {100 * r['front_error_lag']:.1f} % | "
              f"{100 * r['front_error_shifted']:.1f} % |")


if __name__ == "__main__":
    main()
