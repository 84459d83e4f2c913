"""Pair geometry computed once per rate evaluation and shared by every physics term.

For the Nf fluid rows of the neighbour list (fluid particles come first in every array):
  j      (Nf, K) neighbour index (N marks an empty slot)
  fluid  (Nf, K) bool, slot holds a fluid neighbour within the kernel support
  wall   (Nf, K) bool, slot holds a boundary (wall or gate) neighbour
  r      (Nf, K, 2) r_ij = r_i - r_j, m
  r2     (Nf, K) |r_ij|^2, m^2
  w      (Nf, K) W_ij, 1/m^2 (zero outside the fluid mask)
  gradw  (Nf, K, 2) grad_i W_ij, 1/m^3 (zero outside the fluid mask)
  gradw_wall (Nf, K, 2) grad_i W_ib for boundary neighbours within the support (else zero)
  v      (Nf, K, 2) v_ij = v_i - v_j, m/s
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
    r: jax.Array
    r2: jax.Array
    w: jax.Array
    gradw: jax.Array
    gradw_wall: jax.Array
    v: jax.Array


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
    r = position[:n_fluid, None, :] - position[jc]
    r2 = jnp.sum(r * r, axis=-1)
    q = safe_norm(r2) / h
    fluid = valid & (j < n_fluid) & (q < kernels.SUPPORT)
    wall = valid & (j >= n_fluid)
    w = jnp.where(fluid, kernels.w(q, h), 0.0)
    f = kernels.f_over_r(q, h)
    gradw = r * jnp.where(fluid, f, 0.0)[..., None]
    gradw_wall = r * jnp.where(wall & (q < kernels.SUPPORT), f, 0.0)[..., None]
    v = velocity[:n_fluid, None, :] - velocity[jc]
    return Pairs(j=jc, fluid=fluid, wall=wall, r=r, r2=r2, w=w, gradw=gradw,
                 gradw_wall=gradw_wall, v=v)
