"""Neighbour search: a thin wrapper over jax-md's cell-list / Verlet neighbour list.

The list is jax-md `Dense` format: `idx` (N, K) with the value N in unused slots. It holds every
pair closer than `2h + skin`; jax-md rebuilds it inside `update` only when some particle has
moved more than skin/2 since the last build (Verlet skin), so it stays exact for pairs within
the kernel support 2h. Capacity K is fixed at allocation; an overflow sets a sticky error bit
that the host loop (rollout.py) checks after every chunk, then reallocates and redoes the chunk.

Positions are shifted by `origin` before they reach jax-md so the cell-list box
(tank + one support radius of margin on every side) starts at 0.

The rebuild inside the step (`update`, `_rebuild`) keeps jax-md's cell list (its space
partitioning: its cells, their hash and each particle's slot) and builds the Dense list from it
(`cells.dense_list`: the candidates of the 3 x 3 cells around each particle, one distance test
each, compacted straight into the K slots in jax-md's own candidate order), the same list as
jax-md's element for element (tested), 2.8x faster than jax-md's Dense build (0.56 against 1.55
us per particle on the dam break, `benchmarks/profile_step.py`). Allocation (host side) sizes the
cells and K by jax-md's rules and builds the list with the same rebuild, compiled: jax-md's list
element for element (tested) in 0.4-0.9 s instead of 2.3-3 s at each new particle count, and with
one set of jax-md's cell-list functions per search geometry, so a list allocated again at a shape
seen before has the same static fields and reuses the programs compiled for it (jax-md makes new
ones at every allocate).

With `n_fluid` set, each build also lists the wall rows (`Neighbors.wall_rows`): the fluid rows
that hold a boundary neighbour, 6-15 % of them in a dam break. The wall terms (repulsion, the
walls' pressure, continuity and friction) are summed over those rows only (step.make_rates):
every other row has no boundary neighbour in its list, so its wall terms are exactly zero; on
the dam break at dp 0.02 this is ~1.2x per step. The rows have their own capacity (sized at
allocation with headroom), and outgrowing it sets an overflow bit of its own, which every
check of the list sees like a full row (`Neighbors.did_buffer_overflow`); rollouts, fits and
ensembles then grow only the sub-lists (`NeighborSearch.grow_sublists`, `sublists_only`) and
keep K.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from . import cells
from .jaxmd import jax_md_dataclasses, partition, space


PEC = partition.PartitionErrorCode


@functools.lru_cache(maxsize=32)
def _neighbor_fn(box, cutoff, skin, capacity_multiplier):
    """One jax-md neighbour function per search geometry: lists allocated from it share their
    static update function, so a rerun (or a reallocation to a capacity seen before) reuses the
    compiled step instead of recompiling it."""
    displacement, _ = space.free()
    return partition.neighbor_list(displacement, jnp.asarray(box), cutoff, dr_threshold=skin,
                                   capacity_multiplier=capacity_multiplier,
                                   format=partition.Dense)


@jax_md_dataclasses.dataclass
class Neighbors(partition.NeighborList):
    """jax-md's NeighborList plus two compact sub-lists, built with it (None without n_fluid):

      wall_rows (W,) int32  the fluid rows (< n_fluid) whose list holds a boundary neighbour,
                            in order, padded with N (no row)
      wall_idx (W, S)       the boundary neighbours of each (N in empty slots)
      wet_rows (B,)         the boundary rows whose list holds a fluid neighbour (the walls'
                            Adami pressure is 0 elsewhere), padded with N
      wet_idx (B, T)        the fluid neighbours of each
    """

    wall_rows: jax.Array | None = None
    wall_idx: jax.Array | None = None
    wet_rows: jax.Array | None = None
    wet_idx: jax.Array | None = None

    @property
    def did_buffer_overflow(self):
        """jax-md's overflow bits, or a sub-list's (SUBLIST_OVERFLOW): every check of the list
        (rollouts, ensembles, fits) sees both."""
        return self.error.code & (PEC.NEIGHBOR_LIST_OVERFLOW | PEC.CELL_LIST_OVERFLOW
                                  | SUBLIST_OVERFLOW)


SUBLISTS = ("wall_rows", "wall_idx", "wet_rows", "wet_idx")  # Neighbors' fields beyond jax-md's
SUBLIST_HEADROOM = 1.5  # x the rows of a sub-list at allocation, + 64, + 16 per extra slot asked
SUBLIST_MAX_SHARE = 0.4  # no sub-lists when the wall rows' room exceeds this share of the fluid
                         # rows (a slump spread on its floor: 2x slower with them, measured)
SUBLIST_OVERFLOW = 16  # an error bit of its own (jax-md's are 1-8): a reallocation then grows
                       # the sub-lists and leaves the main list's K alone


@dataclasses.dataclass(frozen=True)
class NeighborSearch:
    """allocate(R, extra) on the host; update(R, nbrs) inside jit."""

    origin: tuple
    box: tuple
    cutoff: float
    skin: float
    capacity_multiplier: float = 1.25
    n_fluid: int = 0  # > 0: build the sub-lists (Neighbors.wall_rows etc.) with every list
    sublist_max_share: float = SUBLIST_MAX_SHARE  # no sub-lists above this share of wall rows
    sublist_headroom: float = SUBLIST_HEADROOM  # x the rows a sub-list needs at allocation

    def _fn(self):
        return _neighbor_fn(tuple(self.box), self.cutoff, self.skin, self.capacity_multiplier)

    def _shift(self, position):
        return position - jnp.asarray(self.origin, position.dtype)[None, :]

    def allocate(self, position, extra_capacity: int = 0, grow_from=None):
        """A list of these positions with capacity_multiplier x their occupancy plus
        extra_capacity slots. grow_from: the list that overflowed, when reallocating (`grow`):
        K is then never below its K (8 above it when its rows ran out), the cells' capacity 8
        above its when its cell list ran out, and sub-lists that ran out get at least twice its
        rows and 4 more slots."""
        with jax.numpy_rank_promotion("allow"):  # jax-md broadcasts implicitly
            return self._allocate(position, extra_capacity, grow_from)

    def _allocate(self, position, extra_capacity, grow_from=None):
        r = self._shift(position)
        if self._cell_list_fns() is None:  # a box under 3 cells a side: jax-md's all-pairs list
            nbrs = self._jax_md_allocate(r, extra_capacity, grow_from)
        else:
            nbrs = self._sized_allocate(r, extra_capacity, grow_from)
        outgrow = (grow_from if grow_from is not None and grow_from.error.code & SUBLIST_OVERFLOW
                   else None)
        return self._host_sublists(Neighbors(**_base_fields(nbrs)), extra_capacity, outgrow)

    def with_sublists(self, nbrs, extra_capacity: int = 0):
        """nbrs's main list (its K, its cell list) with this search's sub-lists, sized as an
        allocation with extra_capacity sizes them: `allocate` of the same positions and extra."""
        return self._host_sublists(Neighbors(**_base_fields(nbrs)), extra_capacity, None)

    def _want(self, k, extra_capacity, grow_from):
        """The capacity asked for: jax-md's k + extra_capacity, never below the list it grows
        from (8 slots above it when that list's rows ran out), rounded up to a multiple of 8 (so
        that reallocations reuse compiled shapes)."""
        floor = 0
        if grow_from is not None:
            full = int(grow_from.error.code) & PEC.NEIGHBOR_LIST_OVERFLOW
            floor = grow_from.idx.shape[1] + (8 if full else 0)
        want = max(k + int(extra_capacity), floor)
        return want + (-want) % 8

    def _jax_md_allocate(self, r, extra_capacity, grow_from):
        nbrs = self._fn().allocate(r)
        k = nbrs.idx.shape[1]
        want = self._want(k, extra_capacity, grow_from)
        if want != k:
            nbrs = self._fn().allocate(r, extra_capacity=want - k)
        return nbrs

    def _sized_allocate(self, r, extra_capacity, grow_from):
        """The list `_jax_md_allocate` gives, element for element (tested; but for a grow_from
        whose cell list ran out: its cells then 8 above that list's, and K as needed, where
        jax-md's allocate grows both by the one extra capacity), with jax-md's sizing
        rules (partition.cell_list and neighbor_list's allocate: a cell capacity of
        capacity_multiplier x the fullest cell, K = capacity_multiplier x the most neighbours,
        both + the extra capacity asked for, K capped at the candidates and at N - 1) applied on
        the host, and the list built by the step's own rebuild (`cells.dense_list`), compiled.
        jax-md allocates op by op, twice here (the second time to round K up): 2.3-3 s at every new
        particle count, most of it compiling its small operations (BENCHMARKS "Allocation")."""
        n, mult = r.shape[0], self.capacity_multiplier
        reach2, cell_size = self.reach ** 2, self.reach  # (jax-md's cells are the reach wide)
        # jax-md's _estimate_cell_capacity counts the fullest cell on the grid of the cells'
        # actual size taken as the least size again (float32 can make it one cell coarser)
        actual = cells.cell_geometry(self.box, cell_size)[0]
        fill = np.bincount(cells.cell_hashes_host(np.asarray(r), self.box, actual)).max()
        cap = int(fill * mult)
        occupancy = int(cells.occupancy(r, tuple(self.box), cell_size, reach2, cap))
        real = np.float64 if jax.config.jax_enable_x64 else np.float32  # jnp's, as jax-md has it

        def k_of(cap, extra):  # neighbor_list's allocate (Dense, self masked)
            return min(int(real(occupancy) * real(mult) + real(extra)), 9 * cap, n - 1)

        k = k_of(cap, 0)
        want = self._want(k, extra_capacity, grow_from)
        if want != k:  # jax-md's second allocate: the extra capacity enlarges the cells too
            cap, k = cap + (want - k), k_of(cap + (want - k), want - k)
        if grow_from is not None and int(grow_from.error.code) & PEC.CELL_LIST_OVERFLOW:
            cap = max(cap, grow_from.cell_list_capacity + 8)  # a full cell list: 8 above it
        idx, cell_over, row_over = cells.dense_list_jit(r, tuple(self.box), cell_size, reach2,
                                                        k, cap)
        code = (PEC.CELL_LIST_OVERFLOW * bool(cell_over)
                | PEC.NEIGHBOR_LIST_OVERFLOW * bool(row_over))
        err = partition.PartitionError(jnp.asarray(code, jnp.uint8))
        return partition.NeighborList(idx, r, err, cap, k, partition.Dense, cell_size,
                                      self._cell_list_fns(), self._fn().update)

    @property
    def reach(self) -> float:
        """The list's reach, 2h + skin: jax-md's cutoff + dr_threshold, its cells' least size."""
        return self.cutoff + self.skin

    def _cell_list_fns(self):
        """jax-md's cell-list functions of this search (None when the box is under 3 cells a
        side: jax-md then lists all pairs), one per geometry: lists allocated again at a shape
        seen before then have the same static fields, and reuse its compiled programs."""
        return cells.cell_list_fns(tuple(self.box), self.reach, self.capacity_multiplier)

    def grow(self, position, nbrs, code, attempt: int):
        """The list to redo a chunk with: nbrs was the chunk's list (of `position`, its start),
        code what ran out (the overflow bits of the list it ended with,
        `Neighbors.did_buffer_overflow`; a batch's codes, of any shape, taken together). The list
        is reallocated with jax-md's sizes of `position` (capacity_multiplier x the fullest cell,
        x the most neighbours), and what ran out at least 8 above nbrs's (K, the cells'
        capacity: `allocate` with grow_from), 8 more per further attempt; its sub-lists are
        sized as at any allocation. (Adding 8 slots to jax-md's K and cells whatever ran out,
        and 16 x 8 rows and 8 slots to the sub-lists, grew the lab case's list from 32 to 48
        slots and its wall rows to 832 x 28 in its default run, every later step paying for
        it.) When only a sub-list ran out, nbrs is kept (its K and its cell list) and only its
        sub-lists are rebuilt, with twice the rows and 4 more slots."""
        code = ran_out(code)
        if sublists_only(code):
            return self.grow_sublists(nbrs)
        full = dataclasses.replace(nbrs, error=partition.PartitionError(
            jnp.asarray(code, jnp.uint8)))  # nbrs, with what ran out
        return self.allocate(position, extra_capacity=8 * (attempt - 1), grow_from=full)

    def grow_sublists(self, nbrs, outgrow=None):
        """nbrs (its K, its cell list) with its sub-lists rebuilt on the host from its own idx,
        with at least twice the rows and 4 more slots of outgrow's (default: nbrs's own)."""
        return self._host_sublists(nbrs, 0, nbrs if outgrow is None else outgrow)

    def _sublist_kinds(self, n: int):
        """(name, first row, end row, which neighbours) of each sub-list, for a list of N = n."""
        nf = self.n_fluid
        return (("wall", 0, nf, lambda j: (j >= nf) & (j < n)), ("wet", nf, n, lambda j: j < nf))

    def _host_sublists(self, nbrs, extra_capacity, outgrow):
        """nbrs with its sub-lists built on the host (numpy: nothing to compile), sized with
        headroom (and outgrowing outgrow's: None, or a list whose sub-lists ran out)."""
        n, nf = nbrs.idx.shape[0], self.n_fluid
        if not 0 < nf < n:
            return nbrs
        idx = np.asarray(nbrs.idx)
        lists = {}
        for name, lo, hi, other in self._sublist_kinds(n):
            per_row = np.sum(other(idx[lo:hi]), axis=1)
            w = self.sublist_headroom * np.count_nonzero(per_row) + 64 + 16 * int(extra_capacity)
            width = min(hi - lo, 64 * int(np.ceil(w / 64)))
            slots = per_row.max() + 2 + int(extra_capacity)
            slots = min(idx.shape[1], 4 * int(np.ceil(slots / 4)))
            old = getattr(outgrow, name + "_idx", None)
            if old is not None:
                width = max(width, min(hi - lo, 2 * old.shape[0]))
                slots = max(slots, min(idx.shape[1], old.shape[1] + 4))
            if name == "wall" and width > self.sublist_max_share * nf:
                # most rows touch a wall: the sums over every slot
                return without_sublists(nbrs)
            rows, cols = _sublist_host(idx, lo, hi, other, width, slots)
            lists[name + "_rows"], lists[name + "_idx"] = jnp.asarray(rows), jnp.asarray(cols)
        return dataclasses.replace(nbrs, **lists)

    def _with_sublists(self, nbrs, wall_width: int, wall_slots: int, wet_width: int,
                       wet_slots: int):
        """nbrs (a jax-md list of this search) as Neighbors with its wall and wet lists, of the
        given widths (rows) and slots. Outgrowing either sets the SUBLIST_OVERFLOW bit."""
        n = nbrs.idx.shape[0]
        (_, lo, hi, other), (_, lo2, hi2, other2) = self._sublist_kinds(n)
        wall_rows, wall_idx, over_wall = _sublist(nbrs.idx, lo, hi, other, wall_width, wall_slots)
        wet_rows, wet_idx, over_wet = _sublist(nbrs.idx, lo2, hi2, other2, wet_width, wet_slots)
        err = nbrs.error.update(SUBLIST_OVERFLOW, over_wall | over_wet)
        return Neighbors(**dict(_base_fields(nbrs), error=err), wall_rows=wall_rows,
                         wall_idx=wall_idx, wet_rows=wet_rows, wet_idx=wet_idx)

    def update(self, position, nbrs, axis_name=None):
        """Rebuild when some particle moved more than skin/2 since the last build.

        axis_name: the vmap axis of an ensemble. A per-list `lax.cond` becomes a select under
        vmap, which rebuilds every step (measured: 2x the cost of a step); here the decision is
        taken once for the whole batch (any member past skin/2 rebuilds all), so the cond stays
        a cond."""
        with jax.numpy_rank_promotion("allow"):
            r = self._shift(position)
            # a box under 3 cells a side has no cell list: jax-md's all-pairs build
            build = self._rebuild if nbrs.cell_list_fn is not None else self.jax_md_rebuild
            plain = build
            if getattr(nbrs, "wall_idx", None) is not None:
                shapes = nbrs.wall_idx.shape + nbrs.wet_idx.shape
                build = lambda r, nb: self._with_sublists(plain(r, nb), *shapes)
            else:  # the same pytree from both branches of the cond
                build = lambda r, nb: Neighbors(**_base_fields(plain(r, nb)))
            moved = jnp.max(jnp.sum((r - nbrs.reference_position) ** 2, axis=-1))
            if axis_name is not None:
                moved = jax.lax.pmax(moved, axis_name)
            return jax.lax.cond(moved > (0.5 * self.skin) ** 2, lambda nb: build(r, nb),
                                lambda nb: nb, nbrs)

    def jax_md_rebuild(self, r, nbrs):
        """jax-md's own Dense build of positions r (shifted), forced (a reference position far
        away fails its skin test): the fallback without a cell list, and the benchmarks'
        comparison."""
        plain = partition.NeighborList(**_base_fields(nbrs))  # the type jax-md's cond returns
        with jax.numpy_rank_promotion("allow"):
            return Neighbors(**_base_fields(dataclasses.replace(
                plain, reference_position=r + 2.0 * self.cutoff).update(r)))

    def _rebuild(self, r, nbrs):
        """The Dense list of positions r (shifted) at the list's capacity (`cells.dense_list`),
        with the list's overflow bits set as jax-md sets them."""
        idx, cell_over, row_over = cells.dense_list(r, self.box, nbrs.cell_size,
                                                    self.reach ** 2, nbrs.idx.shape[1],
                                                    nbrs.cell_list_capacity)
        err = nbrs.error.update(PEC.CELL_LIST_OVERFLOW, cell_over)
        err = err.update(PEC.NEIGHBOR_LIST_OVERFLOW, row_over)
        return dataclasses.replace(nbrs, idx=idx, reference_position=r, error=err)


def without_sublists(nbrs):
    """nbrs with no sub-lists: every wall term then runs over every row's slots."""
    return dataclasses.replace(nbrs, **dict.fromkeys(SUBLISTS))


def _sublist(idx, lo: int, hi: int, other, width: int, slots: int):
    """The rows lo..hi-1 of the Dense list idx (N, K) that hold a neighbour j with other(j),
    compacted: rows (width,) int32 in order, padded with N; cols (width, slots), those
    neighbours of each, N in empty slots; and whether some were left out (overflow)."""
    n = idx.shape[0]
    has = jnp.any(other(idx[lo:hi]), axis=1)
    count = jnp.cumsum(has.astype(jnp.int32))
    dest = jnp.where(has, jnp.minimum(count - 1, width), width)  # width: a dump slot
    rows = jnp.full((width + 1,), n, jnp.int32).at[dest].set(
        jnp.arange(lo, hi, dtype=jnp.int32))[:width]
    j = idx[jnp.minimum(rows, n - 1)]  # (width, K), compacted to the other kind
    keep = other(j) & (rows < n)[:, None]
    slot = cells.running_count(keep)
    col = jnp.where(keep, jnp.minimum(slot - 1, slots), slots)
    dest = (jnp.arange(width, dtype=jnp.int32)[:, None] * (slots + 1) + col).reshape(-1)
    cols = jnp.full((width * (slots + 1),), n, j.dtype).at[dest].set(j.reshape(-1))
    over = count[-1] > width
    if slot.shape[1]:  # (a list of 0 slots has no row to overflow)
        over = over | (jnp.max(slot[:, -1]) > slots)
    return rows, cols.reshape(width, slots + 1)[:, :slots], over


def _sublist_host(idx, lo, hi, other, width, slots):
    """`_sublist` on the host (numpy, for the allocation: no compilation), the same layout;
    sized to fit."""
    n = idx.shape[0]
    found = lo + np.flatnonzero(np.any(other(idx[lo:hi]), axis=1))
    rows = np.full(width, n, np.int32)
    rows[:len(found)] = found
    j = idx[found]
    keep = other(j)
    order = np.argsort(~keep, axis=1, kind="stable")  # the kept ones first, in slot order
    cols = np.full((width, slots), n, np.int32)
    cols[:len(found)] = np.where(np.take_along_axis(keep, order, 1),
                                 np.take_along_axis(j, order, 1), n)[:, :slots]
    return rows, cols


def _base_fields(nbrs) -> dict:
    """The fields of jax-md's NeighborList of nbrs (a NeighborList or a Neighbors)."""
    return {f.name: getattr(nbrs, f.name) for f in dataclasses.fields(partition.NeighborList)}


def describe(nbrs) -> str:
    """The list's room, for messages: "capacity K" and each sub-list's rows x slots."""
    text = f"capacity {nbrs.idx.shape[1]}"
    if getattr(nbrs, "wall_idx", None) is not None:
        text += (f" (wall rows {nbrs.wall_idx.shape[0]} x {nbrs.wall_idx.shape[1]}, "
                 f"wet rows {nbrs.wet_idx.shape[0]} x {nbrs.wet_idx.shape[1]})")
    return text


def sublists_only(code) -> bool:
    """True when an overflow code (Neighbors.did_buffer_overflow, host side; any shape: the
    codes of a batch) says that only sub-lists ran out: the list's K and cell list are enough."""
    return ran_out(code) == SUBLIST_OVERFLOW


def ran_out(code) -> int:
    """The overflow bits of a code (Neighbors.did_buffer_overflow, host side), or of a batch's
    codes of any shape taken together (their bitwise or)."""
    return int(np.bitwise_or.reduce(np.asarray(code, np.int64).ravel()))


def overflowed(nbrs) -> bool:
    """True when the list (or its cell list) ran out of room since allocation (host side)."""
    return bool(nbrs.did_buffer_overflow)


def brute_force_pairs(position: np.ndarray, cutoff: float) -> set:
    """All ordered pairs (i, j), i != j, closer than cutoff: the reference for tests."""
    d = np.linalg.norm(position[:, None, :] - position[None, :, :], axis=-1)
    i, j = np.nonzero((d < cutoff) & ~np.eye(len(position), dtype=bool))
    return set(zip(i.tolist(), j.tolist()))
