import jax.numpy as jnp
import numpy as np

from sphjax.neighbors import NeighborSearch, brute_force_pairs, overflowed


def _pairs(nbrs, n):
    idx = np.asarray(nbrs.idx)
    return {(i, int(j)) for i in range(n) for j in idx[i] if j < n}


def test_neighbor_list_equals_brute_force():
    rng = np.random.default_rng(0)
    pos = rng.uniform([-0.05, -0.05], [1.0, 0.6], size=(700, 2))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.05, skin=0.0)
    nbrs = s.allocate(jnp.asarray(pos))
    assert not overflowed(nbrs)
    assert _pairs(nbrs, len(pos)) == brute_force_pairs(pos, 0.05)


def test_overflow_is_detected_and_reallocation_recovers():
    rng = np.random.default_rng(1)
    sparse = rng.uniform(0, 1.0, size=(400, 2))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 1.2), cutoff=0.06, skin=0.0)
    nbrs = s.allocate(jnp.asarray(sparse))
    dense = sparse.copy()
    dense[:200] = 0.5 + 0.1 * (dense[:200] - 0.5)  # crowd half the particles together
    updated = s.update(jnp.asarray(dense), nbrs)
    assert overflowed(updated)  # never silent
    bigger = s.allocate(jnp.asarray(dense))
    assert not overflowed(bigger)
    assert _pairs(bigger, len(dense)) == brute_force_pairs(dense, 0.06)
