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
  f_over_r       F_ij = (dW/dr)/r on fluid pairs, else 0, 1/m^4: grad_i W_ij = r_ij F_ij (the
                 gradient in eq. 1-3's sums; kernels.f_over_r)
  f_over_r_wall  F_ib on boundary neighbours within the support, else 0, 1/m^4
  vx, vy v_ij = v_i - v_j, m/s
  rows   None, or (for the wall pass, `build_wall`) the fluid row of each of the (W, S) rows
  key    None, or a scalar that is the same for every member of a vmapped batch (`Pairs.shared`)
  flat   static: gathers by `take(..., flat=True)` (a vmapped batch on one device)

A term returns its pair expression: a (Nf, K) array for a scalar rate (density), a pair
(x, y) of them for a vector rate (acceleration). `reduce_slots` sums any number of them over the
slots. Excluded particles (State.active false) need no mask: they are parked out of every
other particle's reach (step.parking_positions). `shared` (`Pairs.shared`) marks a value that
several expressions reuse (a term's coefficient, the per-particle fields), so that it and its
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
    f_over_r: jax.Array
    f_over_r_wall: jax.Array
    vx: jax.Array
    vy: jax.Array
    rows: jax.Array | None = None
    key: jax.Array | None = None
    flat: bool = dataclasses.field(default=False, metadata=dict(static=True))

    def shared(self, x):
        """`shared(x, key=self.key)`: x, computed once (see `shared`)."""
        return shared(x, key=self.key)

    def gather(self, a):
        """a (N,) per particle -> (Nf, K), the neighbour's value in each slot; a scalar (a value
        every particle shares, e.g. the mass of a one-phase scene) stays a scalar."""
        return a if jnp.ndim(a) == 0 else take(a, self.j, self.flat)

    def own(self, a):
        """a (N,) per particle -> (Nf, 1), the row's own value, broadcast against the slots."""
        if self.rows is not None:
            return take(a, self.rows, self.flat)[:, None]
        return a[:self.j.shape[0], None]


def take(a, idx, flat: bool = False):
    """a[idx], a (N,) per particle and idx an integer array of particle indices.

    flat: the call runs under a `vmap` whose members each have their own `a` and `idx` (an
    ensemble's or a fit's batch on one device): JAX batches a[idx] into a gather of (member,
    index) pairs, which XLA:CPU runs several times slower per element than a plain one (the lab
    case's fit batch at dp 0.02: one member under vmap cost 1.74x its own run, 1.15-1.44x with
    these gathers), so the batch gathers instead through one flat index into its (B N,)
    values, idx + member N. Forward evaluation
    only (no reverse mode: JAX's custom_vmap has no transpose). A batch over several devices
    runs each device's members under their own vmap (a shard_map: sphjax.ensemble,
    calibrate/spread.py), so the flat index stays within one device's values."""
    return _take_flat(a, idx) if flat else a[idx]


@jax.custom_batching.custom_vmap
def _take_flat(a, idx):
    return a[idx]


@_take_flat.def_vmap
def _take_flat_vmap(axis_size, in_batched, a, idx):
    a_batched, idx_batched = in_batched
    if a_batched and idx_batched:
        n = a.shape[1]
        member = jnp.arange(axis_size, dtype=idx.dtype).reshape((-1,) + (1,) * (idx.ndim - 1))
        return a.reshape(-1)[idx + member * n], True
    if a_batched:
        return a[:, idx], True
    return a[idx], idx_batched


def safe_norm(r2):
    """sqrt(r2) with a zero (not NaN) gradient at r2 = 0 (the double-where pattern)."""
    pos = r2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)


def build(position, velocity, idx, *, n_fluid: int, h: float, key=None, flat=False) -> Pairs:
    """Pair quantities for the fluid rows of a Dense neighbour list `idx` (N, K). key, flat:
    Pairs.key (the `shared` predicate's source) and Pairs.flat (`take`)."""
    n = position.shape[0]
    j = idx[:n_fluid]
    valid = j < n
    jc = jnp.where(valid, j, 0)
    if flat:  # stored once: under vmap the fluid rows of (B, N, K) are not contiguous, and
        jc = shared(jc, key)  # every gather recomputing the slice from them ran ~4x slower
    x, y = position[:, 0], position[:, 1]
    rx = x[:n_fluid, None] - take(x, jc, flat)
    ry = y[:n_fluid, None] - take(y, jc, flat)
    r2 = rx * rx + ry * ry
    q = safe_norm(r2) / h
    inside = valid & (q < kernels.SUPPORT)
    fluid = inside & (j < n_fluid)
    wall = valid & (j >= n_fluid)
    f_over_r = kernels.f_over_r(q, h)
    u, v = velocity[:, 0], velocity[:, 1]
    return Pairs(j=jc, fluid=fluid, wall=wall, rx=rx, ry=ry, r2=r2,
                 w=jnp.where(fluid, kernels.w(q, h), 0.0),
                 f_over_r=jnp.where(fluid, f_over_r, 0.0),
                 f_over_r_wall=jnp.where(wall & inside, f_over_r, 0.0),
                 vx=u[:n_fluid, None] - take(u, jc, flat), vy=v[:n_fluid, None] - take(v, jc, flat),
                 key=key, flat=flat)


def build_wall(position, velocity, boundary, wall_idx, rows, *, n_fluid: int, h: float,
               key=None, flat=False) -> Pairs:
    """Pairs of the fluid rows `rows` (W,) with their boundary neighbours `wall_idx` (W, S)
    (neighbors.Neighbors): the wall terms' pass (fluid is all false; a padding row or slot,
    index N, is masked out). `own` reads the rows' values. boundary: (position, velocity) of the
    boundary particles alone, (N - Nf, 2) each, which the neighbours' are read from: the values of
    rows Nf on of position and velocity, but with a tangent that is zero where the walls' motion
    does not depend on the differentiated parameters (then no tangent is gathered for them: the
    lab case's fit's one-tangent program 0.93-0.94 of its time)."""
    n = position.shape[0]
    wall = wall_idx < n
    jc = jnp.where(wall, wall_idx, 0)
    jb = jnp.where(wall, wall_idx - n_fluid, 0)  # the same neighbours in the boundary's arrays
    own = jnp.minimum(rows, n - 1)
    x, y = position[:, 0], position[:, 1]
    u, v = velocity[:, 0], velocity[:, 1]
    (xb, yb), (ub, vb) = boundary[0].T, boundary[1].T
    rx = take(x, own, flat)[:, None] - take(xb, jb, flat)
    ry = take(y, own, flat)[:, None] - take(yb, jb, flat)
    r2 = rx * rx + ry * ry
    q = safe_norm(r2) / h
    f_over_r = jnp.where(wall & (q < kernels.SUPPORT), kernels.f_over_r(q, h), 0.0)
    zero = jnp.zeros_like(r2)
    return Pairs(j=jc, fluid=jnp.zeros_like(wall), wall=wall, rx=rx, ry=ry, r2=r2, w=zero,
                 f_over_r=zero, f_over_r_wall=f_over_r, vx=take(u, own, flat)[:, None] - take(ub, jb, flat),
                 vy=take(v, own, flat)[:, None] - take(vb, jb, flat), rows=own, key=key, flat=flat)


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


def shared(x, key=None):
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
    reads its predicate back to the host.

    key: a scalar the predicate is made of (default: x's first element). Under `vmap` a
    predicate that differs between the members turns the conditional into a select of both
    branches, and the boundary goes: a vmapped step passes a key that is the same for every
    member (`make_rates(..., axis_name)`: the evaluation's time, reduced over the batch), and
    the cond stays a cond."""
    with jax.named_scope(SHARED):
        return jax.lax.platform_dependent(x, cpu=lambda x: _stored(x, key),
                                          default=lambda x: x)


def _stored(x, key):
    filled = [a for a in jax.tree.leaves(x) if a.size]
    if not filled:  # nothing to store (a list with no slots)
        return x
    x0 = filled[0].ravel()[0] if key is None else key
    return jax.lax.cond(x0 == x0, lambda a: a,
                        lambda a: jax.tree.map(jax.lax.optimization_barrier, a), x)


SHARED = "shared"  # the name scope of `shared`'s conditionals (in profiles and jaxprs)
