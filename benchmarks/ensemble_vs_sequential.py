"""Ensemble of gate speeds in one vmapped rollout vs the same runs one after another.

    python benchmarks/ensemble_vs_sequential.py [--members 8] [--dp 0.014] [--t-end 0.3]

Prints JSON lines and a Markdown table: wall time of the ensemble (compile paid once), of
sequential runs that recompile each time (as separate `sphjax run` calls would), and of
sequential runs that reuse one compiled step. Timings only; nothing is asserted.
"""
import argparse
import json
import time

import jax
import numpy as np

from sphjax import ensemble, rollout
from sphjax.step import make_step, neighbor_search


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--dp", type=float, default=0.014)
    ap.add_argument("--t-end", type=float, default=0.3)
    a = ap.parse_args()
    cfgs, keys, grid = ensemble.members("lab_gate", [f"dp={a.dp}", f"t_end={a.t_end}"],
                                        [("gate.speed", list(np.linspace(0.2, 1.2, a.members)))])
    scene, particles, params = ensemble.batch(cfgs)
    rows = []
    t0 = time.perf_counter()
    out = ensemble.simulate_ensemble(scene, particles, params, progress=False)
    rows.append(dict(mode="ensemble (vmap, one compile)", wall_s=time.perf_counter() - t0,
                     compile_and_first_chunk_s=out["first_chunk_s"], devices=out["devices"]))
    member = lambda m: jax.tree.map(lambda x: x[m], params)
    t0, first = time.perf_counter(), 0.0
    for m in range(a.members):
        r = rollout.simulate(scene, particles, member(m), progress=False, step=make_step(scene, particles))
        first += r["first_chunk_s"]
    rows.append(dict(mode="sequential, recompiling each run", wall_s=time.perf_counter() - t0,
                     compile_and_first_chunk_s=first))
    # one step function and one neighbour list for every run: each jax-md allocation builds a
    # new (static) cell-list function, which alone would force a recompile per run
    step = make_step(scene, particles)
    nbrs = neighbor_search(scene).allocate(rollout.initial_state(scene, particles).position)
    t0, first = time.perf_counter(), 0.0
    for m in range(a.members):
        r = rollout.simulate(scene, particles, member(m), progress=False, step=step, nbrs=nbrs)
        first += r["first_chunk_s"]
    rows.append(dict(mode="sequential, one compiled step", wall_s=time.perf_counter() - t0,
                     compile_and_first_chunk_s=first))
    meta = dict(members=a.members, n_fluid=scene.n_fluid, steps=scene.n_frames * scene.steps_per_frame,
                backend=jax.default_backend(), devices=jax.device_count())
    for r in rows:
        print(json.dumps({**meta, **r}))
    print(f"\n{a.members} gate speeds, lab case dp = {a.dp} ({scene.n_fluid} fluid particles), "
          f"t_end = {a.t_end} s, {jax.device_count()} {jax.default_backend()} device(s)\n")
    print("| mode | wall time (s) | compile + first chunk (s) |\n|---|---|---|")
    for r in rows:
        print(f"| {r['mode']} | {r['wall_s']:.1f} | {r['compile_and_first_chunk_s']:.1f} |")


if __name__ == "__main__":
    main()
