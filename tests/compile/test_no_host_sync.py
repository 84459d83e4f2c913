"""Nothing inside a compiled chunk syncs to the host (issue 12, item 6): the forward chunk that
`rollout.simulate` runs, as benchmarks/gpu_throughput.py checks it before timing, has no
callback or in/outfeed in its jaxpr, and the check does find one that is there."""
import os
import sys

import jax

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "../../benchmarks"))
from gpu_throughput import host_syncs  # noqa: E402

from sphjax import case, rollout  # noqa: E402
from sphjax.step import make_step, neighbor_search  # noqa: E402


def test_forward_chunk_has_no_host_sync():
    scene, particles, params = case.build(case.load("dam_break", ["dp=0.1"]))
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    step = make_step(scene, particles)
    assert host_syncs(rollout.make_chunk(step, 3), state, params, nbrs) == []

    def printing(s, p, nb):
        jax.debug.callback(print, s.time)  # a host sync inside the scan: must be found
        return step(s, p, nb)

    printing.prime = step.prime  # the wrapped step's one-evaluation scheme primes as it does
    found = host_syncs(rollout.make_chunk(printing, 3), state, params, nbrs)
    assert found and all("callback" in name for name in found)
