"""Neighbour search: a thin wrapper over jax-md's cell-list / Verlet neighbour list.

The list is jax-md `Dense` format: `idx` (N, K) with the value N in unused slots. It holds every
pair closer than `2h + skin`; jax-md rebuilds it inside `update` only when some particle has
moved more than skin/2 since the last build (Verlet skin), so it stays exact for pairs within
the kernel support 2h. Capacity K is fixed at allocation; an overflow sets a sticky error bit
that the host loop (rollout.py) checks after every chunk, then reallocates and redoes the chunk.

Positions are shifted by `origin` before they reach jax-md so the cell-list box
(tank + one support radius of margin on every side) starts at 0.
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition, space


@functools.lru_cache(maxsize=32)
def _neighbor_fn(box, cutoff, skin, capacity_multiplier):
    """One jax-md neighbour function per search geometry: lists allocated from it share their
    static update function, so a rerun (or a reallocation to a capacity seen before) reuses the
    compiled step instead of recompiling it."""
    displacement, _ = space.free()
    return partition.neighbor_list(displacement, jnp.asarray(box), cutoff, dr_threshold=skin,
                                   capacity_multiplier=capacity_multiplier,
                                   format=partition.Dense)


@dataclasses.dataclass(frozen=True)
class NeighborSearch:
    """allocate(R, extra) on the host; update(R, nbrs) inside jit."""

    origin: tuple
    box: tuple
    cutoff: float
    skin: float
    capacity_multiplier: float = 1.25

    def _fn(self):
        return _neighbor_fn(tuple(self.box), self.cutoff, self.skin, self.capacity_multiplier)

    def _shift(self, position):
        return position - jnp.asarray(self.origin, position.dtype)[None, :]

    def allocate(self, position, extra_capacity: int = 0):
        with jax.numpy_rank_promotion("allow"):  # jax-md broadcasts implicitly
            return self._allocate(position, extra_capacity)

    def _allocate(self, position, extra_capacity):
        # Round capacity up to a multiple of 8 so reallocations reuse compiled shapes.
        nbrs = self._fn().allocate(self._shift(position))
        k = nbrs.idx.shape[1]
        extra = int(extra_capacity) + (-(k + extra_capacity)) % 8
        if extra:
            nbrs = self._fn().allocate(self._shift(position), extra_capacity=extra)
        return nbrs

    def update(self, position, nbrs, axis_name=None):
        """Rebuild when some particle moved more than skin/2 since the last build.

        axis_name: the vmap axis of an ensemble. jax-md's per-list `lax.cond` becomes a select
        under vmap, which rebuilds every step (measured: 2x the cost of a step); here the
        decision is taken once for the whole batch (any member past skin/2 rebuilds all), so the
        cond stays a cond."""
        with jax.numpy_rank_promotion("allow"):
            r = self._shift(position)
            if axis_name is None:
                return nbrs.update(r)
            moved = jnp.max(jnp.sum((r - nbrs.reference_position) ** 2, axis=-1))
            rebuild = jax.lax.pmax(moved, axis_name) > (0.5 * self.skin) ** 2
            # A reference position far away makes jax-md's own check pass in every member.
            force = lambda nb: dataclasses.replace(
                nb, reference_position=r + 2.0 * self.cutoff).update(r)
            return jax.lax.cond(rebuild, force, lambda nb: nb, nbrs)


def overflowed(nbrs) -> bool:
    """True when the list (or its cell list) ran out of room since allocation (host side)."""
    return bool(nbrs.did_buffer_overflow)


def brute_force_pairs(position: np.ndarray, cutoff: float) -> set:
    """All ordered pairs (i, j), i != j, closer than cutoff: the reference for tests."""
    d = np.linalg.norm(position[:, None, :] - position[None, :, :], axis=-1)
    i, j = np.nonzero((d < cutoff) & ~np.eye(len(position), dtype=bool))
    return set(zip(i.tolist(), j.tolist()))
