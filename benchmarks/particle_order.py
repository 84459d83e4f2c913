"""What the order of the particles in memory costs: the dam-break step (the shipped scheme) with
the fluid particles as the case builds them (row by row over the column, so neighbours sit
close in memory), in a random order (a flow that has mixed them completely), and sorted by cell
of 2h (what a reorder at each rebuild would give). The same physics in all three; only the
gathers' memory pattern differs.

    python benchmarks/particle_order.py [--n 2e5] [--steps 20] [--repeats 5]

The case's 1 m x 2 m column at dp = sqrt(2 m^2 / n); one compiled chunk of --steps steps per
order, timed in alternated rounds (medians; the ratio is the per-round median). Prints JSON
lines and a Markdown table; asserts nothing.
"""
import argparse
import dataclasses
import math

import numpy as np
from _common import alternated, compiled_chunk, emit, print_rows

from sphjax import case


def reordered(particles, perm, n_fluid):
    """The particles with the fluid rows in the order perm (boundary rows unchanged)."""
    full = np.concatenate([perm, np.arange(n_fluid, len(particles.mass))])
    return dataclasses.replace(particles, **{f.name: getattr(particles, f.name)[full]
                                             for f in dataclasses.fields(particles)})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=float, default=2e5)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    scene, particles, params = case.build(case.load("dam_break", [f"dp={math.sqrt(2.0 / a.n)!r}"]))
    nf = scene.n_fluid
    cell = np.floor(particles.position[:nf] / (2 * scene.h)).astype(np.int64)
    orders = dict(as_built=np.arange(nf), random=np.random.default_rng(0).permutation(nf),
                  by_cell=np.lexsort((cell[:, 0], cell[:, 1])))
    calls = {k: compiled_chunk(scene, reordered(particles, perm, nf), params, a.steps)[0]
             for k, perm in orders.items()}
    t = alternated(calls, a.repeats)
    rows = []
    for k, v in t.items():
        rows.append(dict(order=k, n_fluid=nf, steps=a.steps, seconds=float(np.median(v)),
                         rounds=v, ratio=float(np.median(np.array(v) / np.array(t["as_built"])))))
        emit(rows[-1])
    print_rows(rows, [("order", lambda r: r["order"]), ("fluid particles", lambda r: f"{nf:,}"),
                      ("steps", lambda r: str(a.steps)), ("s per chunk", lambda r: f"{r['seconds']:.3f}"),
                      ("fluid particle-steps/s", lambda r: f"{nf * a.steps / r['seconds']:.3g}"),
                      ("vs as built", lambda r: f"{r['ratio']:.2f}")])


if __name__ == "__main__":
    main()
