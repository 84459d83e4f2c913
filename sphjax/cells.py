"""jax-md's cell list and the Dense neighbour list built from it: the rebuild inside the step
(`dense_list`) and what an allocation sizes the list by (`occupancy`, `cell_hashes_host`).

The cells, their hash and each particle's slot are jax-md's (`partition.cell_list`), filled with a
faster sort (`cell_ids`); the Dense list holds the candidates of the 3 x 3 cells around each
particle that pass one distance test, compacted into the K slots in jax-md's candidate order, so
it is jax-md's list element for element (tested), built 2.8x faster (BENCHMARKS "Where a step's
time goes"). `neighbors.NeighborSearch` holds the search's geometry and calls these.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .jaxmd import partition

PACKED_SORT_LIMIT = 2**31  # cells x particles below this: the cell fill sorts one int32 key


@functools.lru_cache(maxsize=32)
def cell_list_fns(box, cell_size, capacity_multiplier):
    if not np.all(np.float32(cell_size) < np.asarray(box, np.float32) / np.float32(3.0)):
        return None  # (jax-md's test, in its float32)
    return partition.cell_list(jnp.asarray(box, jnp.float32), cell_size, capacity_multiplier)


def dense_list(r, box, cell_size, reach2, k: int, cap: int):
    """The Dense list (N, K) of positions r (shifted) from jax-md's cell list (`cell_ids`) of
    capacity cap: the candidates of the 3 x 3 cells around each particle in jax-md's order, one
    distance test each (closer than sqrt(reach2), not itself), compacted into the K slots.
    Returns it with whether a cell held more than cap and whether a particle had more than K
    neighbours (its extra neighbours are then dropped)."""
    n = r.shape[0]
    cand, keep, cell_overflow = candidates(r, box, cell_size, reach2, cap)
    count = running_count(keep)  # (n, 9 cap): slot + 1 of each kept candidate
    slot = jnp.where(keep, jnp.minimum(count - 1, k), k)  # k: a dump column, cut below
    dest = (jnp.arange(n, dtype=jnp.int32)[:, None] * (k + 1) + slot).reshape(-1)
    idx = jnp.full((n * (k + 1),), n, cand.dtype).at[dest].set(cand.reshape(-1))
    return idx.reshape(n, k + 1)[:, :k], cell_overflow, jnp.max(count[:, -1]) > k


def candidates(r, box, cell_size, reach2, cap: int):
    """(n, 9 cap) candidate ids of each particle (N where a cell slot is empty), which of them
    are neighbours, and the cell list's overflow bit."""
    n = r.shape[0]
    ids, own_cell, (nx, ny), cell_overflow = cell_ids(r, box, cell_size, cap)
    cell = own_cell[:, None, :] + partition._neighboring_cells_arr(2)[None]
    cell = jnp.mod(cell, jnp.array([nx, ny], jnp.int32))
    flat = (cell[..., 0] + cell[..., 1] * nx).reshape(-1)  # jax-md's cell hash
    cand = ids[flat].reshape(n, 9 * cap)
    # The candidates' positions read by their ids, not from the cell list's position
    # buffer (the same numbers): XLA fuses either gather into the distance test, and the
    # buffer's, through the 3 x 3 cells' indices, cost 1.6x as much (BENCHMARKS "Where a
    # step's time goes").
    at = jnp.minimum(cand, n - 1)
    d2 = (r[:, None, 0] - r[:, 0][at]) ** 2 + (r[:, None, 1] - r[:, 1][at]) ** 2
    keep = (d2 < reach2) & (cand < n) & (cand != jnp.arange(n, dtype=cand.dtype)[:, None])
    return cand, keep, cell_overflow


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def occupancy(r, box, cell_size, reach2, cap: int):
    """The most neighbours any particle has (an allocation's K before its headroom)."""
    return jnp.max(jnp.sum(candidates(r, box, cell_size, reach2, cap)[1], axis=1))


dense_list_jit = jax.jit(dense_list, static_argnums=(1, 2, 3, 4, 5))


def cell_geometry(box, min_cell_size):
    """jax-md's cells (partition._cell_dimensions): their size (1, 2), the cells per side (1, 2)
    int32, their number, and the hash's multipliers (1, 2) int32 (numpy)."""
    box = np.reshape(np.asarray(box, np.float32), (1, -1))  # as jax-md holds it (float32, also
    # with x64: partition.neighbor_list)
    _, cell_size, per_side, cells = partition._cell_dimensions(2, box, min_cell_size)
    mult = np.array([[1, per_side.ravel()[0]]], np.int32)  # partition._compute_hash_constants
    return np.asarray(cell_size), np.asarray(per_side), cells, mult


def cell_hashes_host(r, box, min_cell_size):
    """The cell hash of each particle, `cell_ids`' in numpy (the same float division and
    truncation): for an allocation's cell capacity, nothing compiled."""
    cell_size, per_side, _, mult = cell_geometry(box, min_cell_size)
    with np.errstate(invalid="ignore"):  # a non-finite position: some cell, as in jax-md
        index = np.mod((r / cell_size).astype(np.int32), per_side)  # jnp's promotion
    return np.sum(index * mult, axis=1, dtype=np.int32)


def cell_ids(r, box, min_cell_size, capacity: int):
    """jax-md's cell list of positions r, its ids only: (cells, capacity) particle ids (N in empty
    places), each particle's cell (N, 2), the cells per side (nx, ny) and whether a cell holds more
    than `capacity`. The cells, their hash and the slot of each particle are jax-md's
    (`partition.cell_list`: particles sorted by cell hash, stably, and particle i of the sorted
    order in slot i mod capacity of its cell), so the ids are the same element for element
    (tested); the sort differs: jax-md's stable argsort of the hashes is a sort of (hash, index)
    pairs through a comparator, here the pairs are packed into one int32 key (hash N + index), whose
    sort is 7x faster on the CPU (0.11 against 0.81 ms for 6,208 particles), where they fit."""
    n = r.shape[0]
    cell_size, per_side, cells, mult = cell_geometry(box, min_cell_size)
    index = jnp.mod(jnp.array(r / cell_size, dtype=jnp.int32), per_side)
    hashes = jnp.sum(index * mult, axis=1, dtype=jnp.int32)
    if cells * n < PACKED_SORT_LIMIT:
        key = jax.lax.sort(hashes * n + jnp.arange(n, dtype=jnp.int32))
        sorted_id, sorted_hash = key % n, key // n
    else:  # no room in an int32 key: jax-md's sort
        sorted_id = jnp.argsort(hashes).astype(jnp.int32)
        sorted_hash = hashes[sorted_id]
    slot = sorted_hash * capacity + jnp.arange(n, dtype=jnp.int32) % capacity
    ids = jnp.full((cells * capacity,), n, jnp.int32).at[slot].set(sorted_id)
    # a cell holds more than `capacity` exactly when a run of equal hashes is longer
    over = jnp.any(sorted_hash[capacity:] == sorted_hash[:-capacity]) if n > capacity else False
    nx, ny = (int(c) for c in np.ravel(per_side))
    return ids.reshape(cells, capacity), index, (nx, ny), over


def running_count(mask):
    """Cumulative sum of a (n, m) bool along its rows, as int32. Each row is packed into 32-bit
    words; a column's count is the set bits of the words before its own (their population
    counts, summed) plus those of its own word up to it: two elementwise passes, exact. Alone,
    on (5000, 171) candidates: a scan over the m columns took 4.2x as long, XLA's CPU cumsum
    4.5x; the whole rebuild 0.88-0.96 of its time with the scan (BENCHMARKS "Where a step's
    time goes")."""
    n, m = mask.shape
    w = -(-m // 32)
    bits = jnp.pad(mask, ((0, 0), (0, 32 * w - m))).reshape(n, w, 32).astype(jnp.uint32)
    shift = jnp.arange(32, dtype=jnp.uint32)[None, None, :]
    words = jnp.sum(bits << shift, axis=2, dtype=jnp.uint32)  # distinct bits: the sum is an or
    ones = jax.lax.population_count(words).astype(jnp.int32)
    before = jnp.cumsum(ones, axis=1) - ones  # set bits in the row's earlier words
    upto = words[:, :, None] & ((jnp.uint32(2) << shift) - jnp.uint32(1))  # bits 0..b of the word
    count = before[:, :, None] + jax.lax.population_count(upto).astype(jnp.int32)
    return count.reshape(n, 32 * w)[:, :m]
