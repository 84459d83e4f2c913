"""Skip what a scene doesn't need: cost per particle-step of the single-phase dam-break step,
the two-phase lab step, and the lab step with every option on (all physics terms), at similar N.

    python benchmarks/step_cost.py [--steps 400] [--rounds 7]

Every setup is compiled first; then `rounds` rounds each time every setup once, in turn (so a
slow spell of the machine falls on all of them alike), and each row is the median of its
rounds (wall clock). Prints JSON lines and a Markdown table. Asserts nothing.
"""
import argparse

import numpy as np
from _common import alternated, compiled_chunk, emit, print_rows

from sphjax import case

PC, VERLET = 'integrator="predictor_corrector"', 'integrator="verlet"'
NONE, FOURTAKAS = 'physics.density_diffusion="none"', 'physics.density_diffusion="fourtakas"'
SETUPS = [  # every setting spelled out: the shipped cases' defaults may change
    ("dam break, paper's predictor-corrector", "dam_break", ["dp=0.02", PC, NONE]),
    ("dam break, velocity Verlet", "dam_break", ["dp=0.02", VERLET, NONE]),
    ("dam break, Verlet + Fourtakas diffusion (shipped)", "dam_break", ["dp=0.02", VERLET, FOURTAKAS]),
    ("lab case dp 0.007, predictor-corrector", "lab_gate", ["dp=0.007", PC, NONE]),
    ("lab case dp 0.007, Verlet + Fourtakas (shipped)", "lab_gate", ["dp=0.007", VERLET, FOURTAKAS]),
    ("lab case, HBP law, beta = 1, predictor-corrector", "lab_gate",
     ["dp=0.007", 'sediment.law="hbp"', "beta=1.0", PC, NONE]),
    ("Birnbaum dp 0.0084 (calibration size), predictor-corrector", "birnbaum", ["dp=0.0084", PC, NONE]),
    ("Birnbaum dp 0.0084, velocity Verlet", "birnbaum", ["dp=0.0084", VERLET, NONE]),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args()
    setups, calls = [], {}
    for label, name, over in SETUPS:
        scene, particles, params = case.build(case.load(name, over))
        calls[label], nbrs = compiled_chunk(scene, particles, params, a.steps)
        setups.append((label, scene, nbrs))
    times = alternated(calls, a.rounds)
    rows = []
    for label, scene, nbrs in setups:
        ts = times[label]
        t = float(np.median(ts))
        row = dict(setup=label, n_fluid=scene.n_fluid, capacity=int(nbrs.idx.shape[1]),
                   us_per_particle_step=1e6 * t / (a.steps * scene.n_fluid),
                   particle_steps_per_s=a.steps * scene.n_fluid / t, steps_per_s=a.steps / t,
                   spread=float(np.max(ts) / np.min(ts)))
        rows.append(row)
        emit(row)
    print_rows(rows, [("setup", lambda r: r["setup"]), ("fluid particles", lambda r: str(r["n_fluid"])),
                      ("neighbour capacity", lambda r: str(r["capacity"])),
                      ("us per particle-step", lambda r: f"{r['us_per_particle_step']:.2f}"),
                      ("particle-steps/s", lambda r: f"{r['particle_steps_per_s']:.3g}"),
                      ("steps/s", lambda r: f"{r['steps_per_s']:,.0f}")])

if __name__ == "__main__":
    main()
