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
import json
import math
import time

import jax
import numpy as np

from sphjax import case, rollout
from sphjax.step import make_step, neighbor_search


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
    x = particles.position[:nf]
    cell = np.floor(x / (2 * scene.h)).astype(np.int64)
    orders = dict(as_built=np.arange(nf), random=np.random.default_rng(0).permutation(nf),
                  by_cell=np.lexsort((cell[:, 0], cell[:, 1])))
    runs = {}
    for name, perm in orders.items():
        p = reordered(particles, perm, nf)
        step = make_step(scene, p)
        state = rollout.initial_state(scene, p)
        nbrs = neighbor_search(scene).allocate(state.position)
        state = step.prime(state, params, nbrs)
        f = jax.jit(lambda s, nb, step=step: rollout.scan_steps(step, s, params, nb, a.steps)[0][0])
        jax.block_until_ready(f(state, nbrs))   # compiles
        runs[name] = (f, state, nbrs)
    t = {k: [] for k in runs}
    for _ in range(a.repeats):   # alternated, so that a slow spell of the machine hits all
        for k, (f, s, nb) in runs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(s, nb))
            t[k].append(time.perf_counter() - t0)
    rows = [dict(order=k, n_fluid=nf, steps=a.steps, seconds=float(np.median(v)), rounds=v,
                 ratio=float(np.median(np.array(v) / np.array(t["as_built"])))) for k, v in t.items()]
    for r in rows:
        print(json.dumps(r))
    print("\n| order | fluid particles | steps | s per chunk | fluid particle-steps/s | vs as built |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['order']} | {nf:,} | {a.steps} | {r['seconds']:.3f} | "
              f"{nf * a.steps / r['seconds']:.3g} | {r['ratio']:.2f} |")


if __name__ == "__main__":
    main()
