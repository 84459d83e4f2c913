"""The paper's figure 6: kinetic energy (eq. 27) of the two-phase still tank against time for
several particle spacings, and the picture.

    python benchmarks/still_tank_dp.py [--dp 0.02 0.0125 0.01] [--t-end 2.0] [--out runs/still_tank_dp]
                                       [--set KEY=VALUE ...]

--set: case overrides for every run (e.g. --set integrator='"predictor_corrector"').

Prints one JSON line per dp (max and final E_k, interface drift, wall time, steps, the
worst dt / dt_bound) and writes
still_tank_dp.png. Asserts nothing.
"""
import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sphjax import Phase, case, observe, rollout  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, nargs="+", default=[0.02, 0.0125, 0.01])
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--out", default="runs/still_tank_dp")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    for dp in a.dp:
        cfg = case.load("still_tank_two_phase", [f"dp={dp}", f"t_end={a.t_end}", "output_interval=0.02"]
                        + a.set)
        scene, particles, params = case.build(cfg)
        nf = scene.n_fluid
        sed = particles.phase[:nf] == Phase.SEDIMENT
        t, ek, top = [], [], []

        def on_frame(k, s):
            t.append(float(s.time))
            ek.append(float(observe.kinetic_energy(s.velocity[:nf], particles.mass[:nf])))
            top.append(float(np.max(np.asarray(s.position[:nf])[sed, 1])))

        t0 = time.perf_counter()
        summary = rollout.simulate(scene, particles, params, on_frame=on_frame, progress=False)
        wall = time.perf_counter() - t0
        ax.semilogy(t, np.maximum(ek, 1e-12), label=f"dp = {dp} m ({nf} particles)")
        print(json.dumps(dict(dp=dp, set=a.set, n_fluid=nf, ek_max=max(ek), ek_final=ek[-1],
                              interface_drift_m=max(abs(x - top[0]) for x in top), wall_s=wall,
                              steps=summary["steps"], worst_dt_ratio=summary["worst_dt_ratio"])))
    ax.set(xlabel="t (s)", ylabel="E_k (J/m)", title="two-phase still tank: kinetic energy (eq. 27)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(out / "still_tank_dp.png", dpi=120)
    print(f"picture: {out / 'still_tank_dp.png'}")


if __name__ == "__main__":
    main()
