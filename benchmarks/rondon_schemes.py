"""The Rondon et al. (2011) loose column scored against its data (eq. 26 over the front and the
profiles, the fit's own residuals) on each time-stepping scheme, at a few rheologies, and one
rollout timed (the fit's forward program, after its compiling call).

    python benchmarks/rondon_schemes.py [--dp 0.006] [--mu-max 100] [--points 0.01,120 0.0342,17.5 0.05,5]

One CPU device (a fit's single run). Prints JSON lines and a Markdown table; asserts nothing.
"""
import argparse
import json
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, default=0.006)
    ap.add_argument("--mu-max", type=float, default=100.0)
    ap.add_argument("--points", nargs="+", default=["0.01,120", "0.0342,17.5", "0.05,5"],
                    help="mu_B,tau_B pairs")
    ap.add_argument("--schemes", nargs="+", default=["predictor_corrector", "verlet"])
    a = ap.parse_args()
    from calibrate import observations
    from calibrate.fit import Fit
    from sphjax import case

    points = [tuple(float(v) for v in p.split(",")) for p in a.points]
    rows = []
    for scheme in a.schemes:
        cfg = case.load("rondon_loose", [f"dp={a.dp}", f"sediment.mu_max={a.mu_max}",
                                         f'integrator="{scheme}"'])
        obs = observations.from_dataset("rondon_loose", t_end=cfg["t_end"])
        fit = Fit(cfg, obs, ["sediment.mu_B", "sediment.tau_B"],
                  bounds=[[1e-4, 5.0], [0.05, 500.0]])
        for p in points:
            z = np.asarray(fit.to_z(list(p)))
            fit._res(z)   # compiles (once per scheme), grows the list if it runs out
            t0 = time.perf_counter()
            r, (_, aux) = fit._res(z)   # on the host when it returns
            row = dict(dp=a.dp, scheme=scheme, mu_B=p[0], tau_B=p[1],
                       eq26=fit.error(np.asarray(r)), run_s=time.perf_counter() - t0,
                       unstable=bool(np.any(np.asarray(aux["unstable"]))))
            print(json.dumps(row), flush=True)
            rows.append(row)
    print("\n| scheme | mu_B (Pa s) | tau_B (Pa) | eq. 26 | one rollout (s) |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scheme']} | {r['mu_B']:g} | {r['tau_B']:g} | {r['eq26']:.4f}"
              f"{' (unstable)' if r['unstable'] else ''} | {r['run_s']:.1f} |")


if __name__ == "__main__":
    main()
