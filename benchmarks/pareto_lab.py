"""Run time against error for the lab case (two-phase, gate): the sediment height at x = 0.05 m
(and 0.14 m) over time at several resolutions, eq. 26 against the finest run.

    python benchmarks/pareto_lab.py [--dp 0.02 0.014 0.01 0.007] [--ref-dp 0.005] [--t-end 0.4]
                                    [--out runs/pareto_lab]

The lab curves of the paper exist only as figures, so the reference is the finest run (a
convergence study, not a validation). The height is the smooth column integral of
`sphjax.observe.sediment_height` with one smoothing width for every resolution (`--width`), so
every run measures the same quantity. Prints JSON lines, a Markdown table and a PNG; asserts
nothing.
"""
import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from _common import print_rows  # noqa: E402

from sphjax import Phase, case, observe, rollout  # noqa: E402

STATIONS = (0.05, 0.14)


def run(dp, t_end, width):
    cfg = case.load("lab_gate", [f"dp={dp}", f"t_end={t_end}"])
    scene, particles, params = case.build(cfg)
    nf = scene.n_fluid
    sed = jnp.asarray(particles.phase[:nf] == Phase.SEDIMENT)
    mass = jnp.asarray(particles.mass[:nf], jnp.dtype(scene.precision))
    x0 = jnp.asarray(STATIONS, mass.dtype)
    heights = []

    def on_frame(k, state):
        vol = mass / state.density[:nf]
        heights.append(np.asarray(observe.sediment_height(state.position[:nf], vol, sed, x0, width)))

    t0 = time.perf_counter()
    s = rollout.simulate(scene, particles, params, on_frame=on_frame, progress=False)
    wall = time.perf_counter() - t0
    times = np.arange(len(heights)) * scene.steps_per_frame * scene.dt
    return dict(dp=dp, n_fluid=nf, steps=s["steps"], wall_s=wall,
                particle_steps_per_s=s["particle_steps_per_s"]), times, np.array(heights)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, nargs="+", default=[0.02, 0.014, 0.01, 0.007])
    ap.add_argument("--ref-dp", type=float, default=0.005)
    ap.add_argument("--t-end", type=float, default=0.4)
    ap.add_argument("--width", type=float, default=0.04, help="smoothing half-width b, m")
    ap.add_argument("--out", default="runs/pareto_lab")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ref, t_ref, h_ref = run(a.ref_dp, a.t_end, a.width)
    print(json.dumps(dict(reference=True, **ref)), flush=True)
    rows, curves = [], {}
    for dp in a.dp:
        row, t, h = run(dp, a.t_end, a.width)
        n = min(len(t), len(t_ref))
        assert np.allclose(t[:n], t_ref[:n], atol=1e-6), "frames at different times"
        for i, x in enumerate(STATIONS):
            row[f"error_x{x}"] = float(observe.relative_rms(h_ref[1:n, i], h[1:n, i]))
        rows.append(row)
        curves[dp] = (t, h)
        print(json.dumps(row), flush=True)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    ax0.loglog([r["wall_s"] for r in rows], [100 * r["error_x0.05"] for r in rows], "o-",
               label="x = 0.05 m")
    ax0.loglog([r["wall_s"] for r in rows], [100 * r["error_x0.14"] for r in rows], "s-",
               label="x = 0.14 m")
    for r in rows:
        ax0.annotate(f"dp {r['dp']}", (r["wall_s"], 100 * r["error_x0.05"]), fontsize=7)
    ax0.set(xlabel="wall time (s)", ylabel=f"eq. 26 vs dp = {a.ref_dp} (%)",
            title="lab case: sediment height, run time vs error")
    ax0.grid(alpha=0.3, which="both")
    ax0.legend(fontsize=8)
    ax1.plot(t_ref, h_ref[:, 0], "k-", lw=2, label=f"dp {a.ref_dp} (reference)")
    for dp, (t, h) in curves.items():
        ax1.plot(t, h[:, 0], "--", label=f"dp {dp}")
    ax1.set(xlabel="t (s)", ylabel="sediment height at x = 0.05 m (m)")
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    fig.savefig(out / "pareto_lab.png", dpi=120)
    print(f"\nreference: dp {a.ref_dp}, {ref['n_fluid']} fluid particles, {ref['steps']} steps, "
          f"{ref['wall_s']:.1f} s")
    print_rows(rows, [("dp (m)", lambda r: str(r["dp"])), ("fluid particles", lambda r: str(r["n_fluid"])),
                      ("steps", lambda r: str(r["steps"])), ("wall (s)", lambda r: f"{r['wall_s']:.1f}"),
                      ("particle-steps/s", lambda r: f"{r['particle_steps_per_s']:.3g}"),
                      ("height x = 0.05 m", lambda r: f"{100 * r['error_x0.05']:.1f} %"),
                      ("height x = 0.14 m", lambda r: f"{100 * r['error_x0.14']:.1f} %")])

if __name__ == "__main__":
    main()
