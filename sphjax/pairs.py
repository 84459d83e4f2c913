"""Pair geometry computed once per rate evaluation and shared by every physics term, and the one
reduction over the neighbour slots that turns the terms' pair expressions into rates.

Every array is (Nf, K), one row per fluid particle (fluid particles come first in every array),
one column per slot of the neighbour list (the wall pass's, `build_wall`: (W, S), a row per
fluid particle near a wall, a column per boundary neighbour), components kept apart (x and y are separate arrays,
"structure of arrays"): XLA then compiles the whole pass into elementwise loops plus one
reduction, where (Nf, K, 2) arrays cost a reduction over the size-2 axis for every dot product.

  j      neighbour index (empty slots point at particle 0 and are masked out)
  fluid  bool, a fluid neighbour within the kernel support (2h)
  wall   bool, a boundary (wall or gate) neighbour in the list (repulsion reaches it at any q)
  rx, ry r_ij = r_i - r_j, m
  r2     |r_ij|^2, m^2
  w      W_ij on fluid pairs, else 0, 1/m^2
  f      F_ij = (dW/dr)/r on fluid pairs, else 0, 1/m^4: grad_i W_ij = r_ij F_ij
  f_wall F_ib on boundary neighbours within the support, else 0, 1/m^4
  vx, vy v_ij = v_i - v_j, m/s
  rows   None, or (for the wall pass, `build_wall`) the fluid row of each of the (W, S) rows

A term returns its pair expression: a (Nf, K) array for a scalar rate (density), a pair
(x, y) of them for a vector rate (acceleration). `reduce_slots` sums any number of them over the
slots. Excluded particles (State.active false) need no mask: they are parked out of every
other particle's reach (step.parking_positions). `shared` marks a value that several
expressions reuse (a term's coefficient, the per-particle fields), so that it and its
derivative are computed once.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from . import kernels


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Pairs:
    j: jax.Array
    fluid: jax.Array
    wall: jax.Array
    rx: jax.Array
    ry: jax.Array
    r2: jax.Array
    w: jax.Array
    f: jax.Array
    f_wall: jax.Array
    vx: jax.Array
    vy: jax.Array
    rows: jax.Array | None = None

    def gather(self, a):
        """a (N,) per particle -> (Nf, K), the neighbour's value in each slot; a scalar (a value
        every particle shares, e.g. the mass of a one-phase scene) stays a scalar."""
        return a if jnp.ndim(a) == 0 else a[self.j]

    def own(self, a):
        """a (N,) per particle -> (Nf, 1), the row's own value, broadcast against the slots."""
        if self.rows is not None:
            return a[self.rows][:, None]
        return a[:self.j.shape[0], None]


def safe_norm(r2):
    """sqrt(r2) with a zero (not NaN) gradient at r2 = 0 (the double-where pattern)."""
    pos = r2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)


def build(position, velocity, idx, *, n_fluid: int, h: float) -> Pairs:
    """Pair quantities for the fluid rows of a Dense neighbour list `idx` (N, K)."""
    n = position.shape[0]
    j = idx[:n_fluid]
    valid = j < n
    jc = jnp.where(valid, j, 0)
    x, y = position[:, 0], position[:, 1]
    rx = x[:n_fluid, None] - x[jc]
    ry = y[:n_fluid, None] - y[jc]
    r2 = rx * rx + ry * ry
    q = safe_norm(r2) / h
    inside = valid & (q < kernels.SUPPORT)
    fluid = inside & (j < n_fluid)
    wall = valid & (j >= n_fluid)
    f = kernels.f_over_r(q, h)
    u, v = velocity[:, 0], velocity[:, 1]
    return Pairs(j=jc, fluid=fluid, wall=wall, rx=rx, ry=ry, r2=r2,
                 w=jnp.where(fluid, kernels.w(q, h), 0.0), f=jnp.where(fluid, f, 0.0),
                 f_wall=jnp.where(wall & inside, f, 0.0),
                 vx=u[:n_fluid, None] - u[jc], vy=v[:n_fluid, None] - v[jc])


def build_wall(position, velocity, wall_idx, rows, *, n_fluid: int, h: float) -> Pairs:
    """Pairs of the fluid rows `rows` (W,) with their boundary neighbours `wall_idx` (W, S)
    (neighbors.Neighbors): the wall terms' pass (fluid is all false; a padding row or slot,
    index N, is masked out). `own` reads the rows' values."""
    n = position.shape[0]
    wall = wall_idx < n
    jc = jnp.where(wall, wall_idx, 0)
    own = jnp.minimum(rows, n - 1)
    x, y = position[:, 0], position[:, 1]
    rx = x[own, None] - x[jc]
    ry = y[own, None] - y[jc]
    r2 = rx * rx + ry * ry
    q = safe_norm(r2) / h
    f = jnp.where(wall & (q < kernels.SUPPORT), kernels.f_over_r(q, h), 0.0)
    u, v = velocity[:, 0], velocity[:, 1]
    zero = jnp.zeros_like(r2)
    return Pairs(j=jc, fluid=jnp.zeros_like(wall), wall=wall, rx=rx, ry=ry, r2=r2, w=zero, f=zero,
                 f_wall=f, vx=u[own, None] - u[jc], vy=v[own, None] - v[jc], rows=own)


def reduce_slots(*exprs):
    """Sum pair expressions over the slots.

    exprs: (Nf, K) arrays, or (x, y) pairs of them, or None (a term the scene does not trace:
    skipped). Returns the sums in the same order and form ((Nf,) or ((Nf,), (Nf,))). The terms of
    one rate are added slot by slot first (`add`), so each rate is one reduction."""
    out = []
    for e in exprs:
        if e is None:
            out.append(None)
        elif isinstance(e, tuple):
            out.append(tuple(jnp.sum(c, axis=1) for c in e))
        else:
            out.append(jnp.sum(e, axis=1))
    return out


def add(*exprs):
    """Sum of pair expressions (scalar or (x, y)), skipping None."""
    exprs = [e for e in exprs if e is not None]
    if not exprs:
        return None
    if isinstance(exprs[0], tuple):
        return tuple(sum(e[c] for e in exprs) for c in range(len(exprs[0])))
    return sum(exprs)


def shared(x):
    """x (any pytree of arrays), unchanged: marks a value that several expressions reuse, so that
    it, and under differentiation its tangent, is computed once and stored.

    XLA:CPU fuses a cheap elementwise producer into each of its consumers and recomputes it
    there: a term's per-slot coefficient in the x and the y sum (and under differentiation
    again in every vmapped tangent), a per-particle field (the Bingham-Cross viscosity, whose
    chain is long, p, c, rho) in every slot that gathers it. An optimization_barrier does not
    stop it; a conditional is a fusion boundary: here x passes through a `lax.cond` whose two
    branches are both the identity (the predicate, which XLA cannot fold, never matters; the
    barrier keeps XLA from merging the branches), and JAX differentiates a cond into a cond
    over the value and its tangent. Measured (BENCHMARKS "Gradient cost", its last
    paragraphs): the lab case's step 0.77-0.80 of its cost, the fit's forward rollout 0.71,
    its forward-mode gradient ~0.7, reverse mode ~0.77. On other platforms (GPU) it is the
    identity (`lax.platform_dependent`): the recomputation is XLA:CPU's, and a GPU conditional
    reads its predicate back to the host."""
    with jax.named_scope(SHARED):
        return jax.lax.platform_dependent(x, cpu=_stored, default=lambda x: x)


def _stored(x):
    filled = [a for a in jax.tree.leaves(x) if a.size]
    if not filled:  # nothing to store (a list with no slots)
        return x
    x0 = filled[0].ravel()[0]
    return jax.lax.cond(x0 == x0, lambda a: a,
                        lambda a: jax.tree.map(jax.lax.optimization_barrier, a), x)


SHARED = "shared"  # the name scope of `shared`'s conditionals (in profiles and jaxprs)
