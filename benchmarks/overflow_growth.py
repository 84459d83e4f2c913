"""What a neighbour-list reallocation leaves a run with: the list a full K is grown to, and the cost
of every later frame on it, by the growth rule of `NeighborSearch.grow` against the rule before it.

    python benchmarks/overflow_growth.py [CASE] [--set KEY=VALUE ...] [--frames 8] [--rounds 7]

Runs the case (default lab_gate, the default case) frame by frame until its list first
overflows, then from the state at that chunk's start compiles `frames` frames on each list:
  - grow: `NeighborSearch.grow` (jax-md's sizes of those positions, and what ran out, K or the
    cells' capacity, at least 8 above the full list's; sub-lists sized as at any allocation);
  - before: the rule before it, jax-md's K and cells + 8 whichever ran out, and 8 more slots
    and 16 x 8 more rows in each sub-list (`allocate(..., extra_capacity=8)`).
Then `rounds` alternated rounds of the frames on each. Prints each list, the medians and the
median of the per-round ratios (JSON and Markdown). Asserts nothing.
"""
import argparse
import json

import jax
import numpy as np
from _common import alternated

from sphjax import case, neighbors, rollout
from sphjax.step import make_step, neighbor_search


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("case", nargs="?", default="lab_gate")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args()
    scene, particles, params = case.build(case.load(a.case, a.set))
    step, search = make_step(scene, particles), neighbor_search(scene)
    chunk = rollout.make_chunk(step, scene.steps_per_frame)
    state = rollout.initial_state(scene, particles)
    nbrs = search.allocate(state.position)
    state = jax.jit(step.prime)(state, params, nbrs)
    for k in range(1, scene.n_frames + 1):
        new, full, _, _ = chunk(state, params, nbrs)
        if neighbors.overflowed(full):
            break
        state, nbrs = new, full
    else:
        print(json.dumps(dict(case=a.case, overflow=None)))
        return
    if neighbors.sublists_only(full.did_buffer_overflow):
        print(json.dumps(dict(case=a.case, overflow_frame=k, sublists_only=True)))
        return  # only sub-lists ran out: grow keeps K, as before
    lists = {"grow": search.grow(state.position, nbrs, full.did_buffer_overflow, 1),
             # the rule before: jax-md's sizes + 8 whatever ran out, never under the full K
             "before": search.allocate(state.position, extra_capacity=8, grow_from=nbrs)}

    def frames(nb):
        def run():
            s, b = state, nb
            for _ in range(a.frames):
                s, b, _, _ = chunk(s, params, b)
            return s.position, b
        return run

    calls = {name: frames(nb) for name, nb in lists.items()}
    still = {name: neighbors.overflowed(jax.block_until_ready(call())[1])  # compiles each
             for name, call in calls.items()}
    t = alternated(calls, a.rounds)
    code = int(full.did_buffer_overflow)
    ran_out = [w for bit, w in ((neighbors.PEC.NEIGHBOR_LIST_OVERFLOW, "K"),
                                (neighbors.PEC.CELL_LIST_OVERFLOW, "the cell list"),
                                (neighbors.SUBLIST_OVERFLOW, "a sub-list")) if code & bit]
    out = dict(case=a.case, overflow_frame=k, full=neighbors.describe(nbrs), ran_out=ran_out,
               lists={n: neighbors.describe(nb) for n, nb in lists.items()},
               overflowed_again=still, frames=a.frames,
               seconds={n: float(np.median(v)) for n, v in t.items()},
               ratio=float(np.median(np.array(t["grow"]) / np.array(t["before"]))))
    print(json.dumps(out))
    print(f"\noverflow at frame {k} of {scene.n_frames}, the full list: {out['full']}; "
          f"ran out: {', '.join(ran_out)}\n")
    print(f"| rule | list after the overflow | {a.frames} frames (s) | against before |")
    print("|---|---|---|---|")
    for n in ("before", "grow"):
        print(f"| {n} | {out['lists'][n]} | {out['seconds'][n]:.2f} | "
              f"{1.0 if n == 'before' else out['ratio']:.2f} |")


if __name__ == "__main__":
    main()
