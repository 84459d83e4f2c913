"""An undersized neighbour list overflows, is reallocated and the chunk redone: the result equals
a run that had ample capacity from the start."""
import jax.numpy as jnp
import numpy as np

from sphjax import case, rollout
from sphjax.step import neighbor_search


def test_overflow_redo_matches_ample_capacity(x64):
    cfg = case.load("cases/dam_break.toml", ["dp=0.05", "t_end=0.1", "output_interval=0.05",
                                             "precision=\"float64\""])
    scene, particles, params = case.build(cfg)
    search = neighbor_search(scene)
    spread = jnp.asarray(particles.position) * 3.0  # 9x fewer neighbours each: far too small
    small = search.allocate(spread)
    ample = rollout.simulate(scene, particles, params, progress=False)
    redone = rollout.simulate(scene, particles, params, progress=False, nbrs=small)
    assert small.idx.shape[1] < ample["neighbor_capacity"]
    assert redone["reallocations"] >= 1
    np.testing.assert_allclose(redone["final_state"].position, ample["final_state"].position,
                               rtol=0, atol=1e-10)  # only the summation order differs
