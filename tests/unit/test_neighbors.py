import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import cells, neighbors
from sphjax.cells import running_count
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


def test_what_ran_out_grows_by_at_least_8_and_nothing_else_grows_with_it():
    """When only K ran out, grow reallocates at jax-md's K of the chunk's start positions
    (capacity_multiplier x the most neighbours), never under the full list's K + 8, and sizes
    the sub-lists as a fresh allocation of those positions does: no extra slots or rows added
    on top (the lab case's default run went from 32 to 48 slots and its wall rows from 768 x 20
    to 832 x 28 so; now 40 and 704 x 20). A full cell list gets 8 more in its cells and keeps
    K; a redone chunk that runs out again, 8 above that list."""
    import dataclasses

    from sphjax.neighbors import PEC

    rng = np.random.default_rng(5)
    nf = 600
    pos = np.concatenate([rng.uniform([0.0, 0.0], [1.0, 0.6], size=(nf, 2)),
                          np.stack([np.linspace(0, 1, 120), np.full(120, -0.01)], 1)])
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.04, skin=0.01, n_fluid=nf)
    fresh = s.allocate(jnp.asarray(pos))
    k = fresh.idx.shape[1]
    tight = dataclasses.replace(fresh, idx=fresh.idx[:, :k - 16])  # a list 16 slots short
    grown = s.grow(jnp.asarray(pos), tight, PEC.NEIGHBOR_LIST_OVERFLOW, 1)
    assert grown.idx.shape == fresh.idx.shape  # jax-md's K here, not K + 8
    for name in neighbors.SUBLISTS:
        assert getattr(grown, name).shape == getattr(fresh, name).shape, name
    np.testing.assert_array_equal(np.asarray(grown.idx), np.asarray(fresh.idx))
    full = s.grow(jnp.asarray(pos), fresh, PEC.NEIGHBOR_LIST_OVERFLOW, 1)
    assert full.idx.shape[1] == k + 8  # the positions' own K was the full one: 8 above it
    again = s.grow(jnp.asarray(pos), full, PEC.NEIGHBOR_LIST_OVERFLOW, 2)
    assert again.idx.shape[1] == k + 16  # the redone chunk ran out again: 8 above that list
    wider_cells = s.grow(jnp.asarray(pos), fresh, PEC.CELL_LIST_OVERFLOW, 1)
    assert wider_cells.cell_list_capacity == fresh.cell_list_capacity + 8
    assert wider_cells.idx.shape[1] == k  # K was enough: not grown with the cells
    for grown in (grown, full, again, wider_cells):
        assert not overflowed(grown)
        assert _pairs(grown, len(pos)) == brute_force_pairs(pos, 0.05)


def test_rebuild_in_the_step_is_jax_mds_list_element_for_element():
    """update() builds the list itself from jax-md's cell list (faster): after the particles
    move past the skin it must hold exactly what jax-md's own build holds, in the same slots,
    and every pair within the cutoff + skin (brute force)."""
    import jax

    rng = np.random.default_rng(2)
    pos = rng.uniform([0.0, 0.0], [1.0, 0.6], size=(900, 2))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.04, skin=0.01)
    nbrs = s.allocate(jnp.asarray(pos), extra_capacity=8)
    moved = pos + rng.normal(0.0, 0.01, size=pos.shape)
    ours = jax.jit(s.update)(jnp.asarray(moved), nbrs)
    r = s._shift(jnp.asarray(moved))
    theirs = s.jax_md_rebuild(r, nbrs)  # jax-md's own build, forced
    assert not overflowed(ours) and not overflowed(theirs)
    np.testing.assert_array_equal(np.asarray(ours.idx), np.asarray(theirs.idx))
    np.testing.assert_array_equal(np.asarray(ours.reference_position), np.asarray(r))
    assert _pairs(ours, len(moved)) == brute_force_pairs(moved, 0.05)
    still = jax.jit(s.update)(jnp.asarray(moved) + 0.001, ours)  # under skin/2: no rebuild
    np.testing.assert_array_equal(np.asarray(still.reference_position), np.asarray(r))


def _wall_lists_by_hand(nbrs, nf):
    """{fluid row: its boundary neighbours} from the full list, the reference for wall_rows."""
    idx, n = np.asarray(nbrs.idx), nbrs.idx.shape[0]
    return {i: sorted(int(j) for j in idx[i] if nf <= j < n) for i in range(nf)
            if np.any((idx[i] >= nf) & (idx[i] < n))}


def _wall_lists_listed(nbrs):
    """{fluid row: its boundary neighbours} as the sub-list wall_rows / wall_idx holds them."""
    rows, wall_idx, n = np.asarray(nbrs.wall_rows), np.asarray(nbrs.wall_idx), nbrs.idx.shape[0]
    return {int(r): sorted(int(j) for j in wall_idx[k] if j < n)
            for k, r in enumerate(rows) if r < n}


def test_wall_rows_list_every_boundary_neighbour_and_overflow_is_never_silent():
    """The wall terms are summed over Neighbors.wall_rows / wall_idx only: after a rebuild
    they must hold every fluid row with a boundary neighbour and each of those neighbours
    (anything left out would be a wall force silently lost), and outgrowing their room must
    set the overflow bit that makes the rollout reallocate."""
    import jax

    rng = np.random.default_rng(3)
    fluid = rng.uniform([0.0, 0.0], [1.0, 0.5], size=(800, 2))
    floor = np.stack([np.arange(-0.02, 1.02, 0.01), np.full(104, -0.01)], 1)
    pos = np.concatenate([fluid, floor, floor - [0.0, 0.01]])
    nf = len(fluid)
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.03, skin=0.01, n_fluid=nf)
    nbrs = s.allocate(jnp.asarray(pos))
    shapes = nbrs.wall_idx.shape + nbrs.wet_idx.shape  # built on the host at allocation ...
    again = jax.jit(lambda nb: s._with_sublists(nb, *shapes))(nbrs)  # ... and in the step
    for key in ("wall_rows", "wall_idx", "wet_rows", "wet_idx"):
        np.testing.assert_array_equal(np.asarray(getattr(again, key)), getattr(nbrs, key))
    moved = pos.copy()
    moved[:nf] += rng.normal(0.0, 0.01, size=fluid.shape)
    moved[:nf, 1] -= 0.01  # every fluid particle moves down: more rows reach the floor
    for lst, at in ((nbrs, pos), (jax.jit(s.update)(jnp.asarray(moved), nbrs), moved)):
        want = _wall_lists_by_hand(lst, nf)
        assert not overflowed(lst) and len(want) > 20
        assert _wall_lists_listed(lst) == want
    crowd = moved.copy()
    crowd[:nf, 1] = rng.uniform(-0.005, 0.02, size=nf)  # all the fluid on the floor
    assert overflowed(jax.jit(s.update)(jnp.asarray(crowd), nbrs))
    assert not overflowed(s.allocate(jnp.asarray(crowd)))


def test_a_sublist_overflow_grows_the_sublists_and_keeps_k():
    """A tall column spread into a layer of the same density: every row keeps its ~20
    neighbours (K is enough) but 4x the rows reach the floor, so only the sub-lists run out
    (neighbors.sublists_only); grow_sublists (what a rollout, a fit and an ensemble do then)
    keeps K and the cell list, doubles the rows, and the next rebuild lists every boundary
    neighbour."""
    import jax

    from sphjax.neighbors import sublists_only

    sp = 0.008
    grid = lambda width: np.stack(np.meshgrid(np.arange(sp / 2, width, sp),  # noqa: E731
                                              np.arange(sp / 2, 0.5, sp)), -1).reshape(-1, 2)
    tall = grid(0.25)
    nf = len(tall)
    wide = grid(1.0)[np.argsort(grid(1.0)[:, 1], kind="stable")][:nf]   # the lowest rows
    x = np.arange(-0.02, 1.02, sp)
    walls = np.concatenate([np.stack([x, np.full(len(x), -sp / 2)], 1),
                            np.stack([x, np.full(len(x), -1.5 * sp)], 1)])
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.015, skin=0.005, n_fluid=nf)
    nbrs = s.allocate(jnp.asarray(np.concatenate([tall, walls])))
    layer = np.concatenate([wide, walls])
    spread = jax.jit(s.update)(jnp.asarray(layer), nbrs)
    assert overflowed(spread) and sublists_only(spread.did_buffer_overflow)
    grown = s.grow(jnp.asarray(layer), nbrs, spread.did_buffer_overflow, 1)
    assert grown.idx.shape == nbrs.idx.shape and grown.cell_list_capacity == nbrs.cell_list_capacity
    assert grown.wall_idx.shape[0] >= 2 * nbrs.wall_idx.shape[0]
    again = jax.jit(s.update)(jnp.asarray(layer), grown)
    assert not overflowed(again)
    want = _wall_lists_by_hand(again, nf)
    assert _wall_lists_listed(again) == want and len(want) > nbrs.wall_idx.shape[0]


def test_sublist_headroom_sizes_the_rows_and_every_wall_neighbour_is_listed():
    """A sub-list gets headroom x the rows that need it + 64, in multiples of 64 (the fit's
    differentiated programs ask for headroom 1.0, NeighborSearch.sublist_headroom): a water
    column on a floor, ~3 of its 31-particle rows near the floor, sized with the default 1.5 and
    with 1.0, both listing every boundary neighbour."""
    import dataclasses
    import math

    sp = 0.008
    col = np.stack(np.meshgrid(np.arange(sp / 2, 0.25, sp), np.arange(sp / 2, 0.5, sp)),
                   -1).reshape(-1, 2)
    nf = len(col)
    x = np.arange(-0.02, 0.27, sp)
    walls = np.concatenate([np.stack([x, np.full(len(x), -sp / 2)], 1),
                            np.stack([x, np.full(len(x), -1.5 * sp)], 1)])
    r = jnp.asarray(np.concatenate([col, walls]))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(0.5, 0.7), cutoff=0.015, skin=0.005, n_fluid=nf)
    rows = {}
    for headroom in (1.5, 1.0):
        nbrs = dataclasses.replace(s, sublist_headroom=headroom).allocate(r)
        want = _wall_lists_by_hand(nbrs, nf)
        rows[headroom] = nbrs.wall_idx.shape[0]
        assert rows[headroom] == min(nf, 64 * math.ceil((headroom * len(want) + 64) / 64))
        assert _wall_lists_listed(nbrs) == want
    assert rows[1.0] < rows[1.5]


IMPORT_CHECK = """
import sys
import sphjax.case, sphjax.rollout, sphjax.neighbors as n
from jax._src import xla_bridge
loaded = sorted(k for k in sys.modules if k.startswith("jax_md"))
assert loaded == ["jax_md.dataclasses", "jax_md.partition", "jax_md.space", "jax_md.util"], loaded
assert not xla_bridge._backends, "importing sphjax started the XLA backend"
import jax_md  # a user's own import afterwards: the whole package, the same submodules
assert hasattr(jax_md, "energy") and jax_md.partition is n.partition
print("ok")
"""


def test_sphjax_imports_only_jax_mds_partitioning_and_a_later_import_gets_all_of_it():
    """Importing sphjax loads jax-md's partitioning without its package __init__ (which imports
    and computes for all of jax-md) and starts no backend; a user's `import jax_md` afterwards
    still gets the whole package."""
    res = subprocess.run([sys.executable, "-c", IMPORT_CHECK], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-2000:]


def test_running_count_is_the_rows_cumulative_sum():
    """The rebuild's compaction counts kept candidates with 32-bit words (cells.running_count):
    exactly numpy's cumsum, for rows shorter than, equal to and longer than one word."""
    rng = np.random.default_rng(3)
    for n, m, p in [(50, 171, 0.17), (7, 32, 0.5), (3, 1, 0.5), (4, 33, 0.9), (5, 64, 1.0),
                    (5, 100, 0.0)]:
        mask = rng.random((n, m)) < p
        out = np.asarray(jax.jit(running_count)(jnp.asarray(mask)))
        assert out.dtype == np.int32
        np.testing.assert_array_equal(out, np.cumsum(mask, axis=1))


def test_cell_fill_is_jax_mds_cell_list_element_for_element(monkeypatch):
    """The rebuild's cell fill (`cells.cell_ids`: one packed int32 key sorted, or jax-md's argsort
    where the key would not fit) puts every particle in jax-md's cell and slot, and sees a cell
    that holds more than its capacity as jax-md does."""
    rng = np.random.default_rng(3)
    pos = rng.uniform([0.0, 0.0], [1.0, 0.6], size=(900, 2))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.04, skin=0.01)
    nbrs = s.allocate(jnp.asarray(pos))
    crowded = pos.copy()
    crowded[:60] = 0.5 + 0.01 * rng.uniform(size=(60, 2))  # 60 in one cell
    for limit in (cells.PACKED_SORT_LIMIT, 0):  # 0: the fallback, jax-md's sort
        monkeypatch.setattr(cells, "PACKED_SORT_LIMIT", limit)
        for p, full in ((pos, False), (crowded, True)):
            r = s._shift(jnp.asarray(p))
            cap = nbrs.cell_list_capacity
            with jax.numpy_rank_promotion("allow"):  # jax-md's hash broadcasts implicitly
                theirs = nbrs.cell_list_fn.update(r, cap)
            ids, cell, (nx, ny), over = cells.cell_ids(r, s.box, nbrs.cell_size, cap)
            assert bool(over) == full == bool(theirs.did_buffer_overflow)
            np.testing.assert_array_equal(np.asarray(cell), np.asarray(theirs.particle_cell_id))
            assert (ny, nx, cap) == theirs.id_buffer.shape[:3]
            if not full:  # (an overflowed list is thrown away: its slots collide)
                np.testing.assert_array_equal(np.asarray(ids), np.asarray(theirs.id_buffer).reshape(-1, cap))


def _allocations_against_jax_md():
    """Allocate on several layouts with ours and with jax-md's own allocate (called as the old
    code did: twice, the second time to round K up): the cell capacity, K, the error bits and
    every slot must be the same."""
    rng = np.random.default_rng(4)
    pos = rng.uniform([0.0, 0.0], [1.0, 0.6], size=(900, 2))
    crowded = pos.copy()
    crowded[:80] = 0.5 + 0.03 * rng.uniform(size=(80, 2))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.04, skin=0.01)
    few = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.25, skin=0.0)
    # a box whose cells jax-md's capacity estimate counts on a grid one cell coarser in y
    # (floor(box / (box / cells)) in float32: 6 for 7)
    coarse = NeighborSearch(origin=(0.0, 0.0), box=(0.65, 0.455), cutoff=0.06, skin=0.0)
    grown_from = s.allocate(jnp.asarray(pos), extra_capacity=40)
    cases = [(s, pos, 0, None), (s, pos, 8, None), (s, crowded, 3, None), (s, pos, 0, grown_from),
             (few, 0.3 + 0.2 * pos[:30], 0, None),  # within 0.25 of each other: K = N - 1
             (coarse, rng.uniform(0.01, 0.44, size=(600, 2)), 0, None)]
    for search, p, extra, grow in cases:
        r = search._shift(jnp.asarray(p))
        ours = search.allocate(jnp.asarray(p), extra_capacity=extra, grow_from=grow)
        with jax.numpy_rank_promotion("allow"):  # jax-md broadcasts implicitly
            theirs = search._jax_md_allocate(r, extra, grow)
        assert (ours.cell_list_capacity, ours.max_occupancy, ours.cell_size) == (
            theirs.cell_list_capacity, theirs.max_occupancy, theirs.cell_size)
        assert int(ours.error.code) == int(theirs.error.code)
        np.testing.assert_array_equal(np.asarray(ours.idx), np.asarray(theirs.idx))
        np.testing.assert_array_equal(np.asarray(ours.reference_position), np.asarray(r))
        assert _pairs(ours, len(p)) == brute_force_pairs(p, search.cutoff + search.skin)
    assert few.allocate(jnp.asarray(cases[4][1])).idx.shape[1] == 29  # N - 1


def test_allocation_is_jax_mds_list_element_for_element():
    """allocate() sizes the list on the host with jax-md's rules and builds it with the step's
    rebuild: jax-md's list, with and without extra capacity, growing from a list, in a crowded
    layout, one whose K is capped at N - 1, one whose capacity estimate jax-md takes on a
    coarser grid."""
    _allocations_against_jax_md()


def test_allocation_is_jax_mds_list_in_float64(x64):
    """The same in float64 (jax-md keeps its box, so its cells, in float32: at box 1.2 and a
    0.05 reach float32 gives 24 cells where float64 would give 23)."""
    _allocations_against_jax_md()


def test_a_list_allocated_again_reuses_the_compiled_program():
    """Two allocations of one search at the same shapes have the same static fields, so a jitted
    function of the list (a rollout's chunk) is compiled once for both: a reallocation to a
    capacity seen before, or a second run with the same step, does not recompile."""
    rng = np.random.default_rng(5)
    pos = jnp.asarray(rng.uniform([0.0, 0.0], [1.0, 0.6], size=(500, 2)))
    s = NeighborSearch(origin=(-0.1, -0.1), box=(1.2, 0.8), cutoff=0.04, skin=0.01)
    f = jax.jit(lambda r, nb: s.update(r, nb).idx)
    first, again = s.allocate(pos), s.allocate(pos)
    np.testing.assert_array_equal(np.asarray(f(pos + 0.01, first)), np.asarray(f(pos + 0.01, again)))
    assert f._cache_size() == 1
    f(pos, s.allocate(pos, extra_capacity=8))  # another K: its own program
    assert f._cache_size() == 2
