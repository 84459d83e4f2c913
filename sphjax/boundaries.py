"""Repulsive boundary particles (Monaghan & Kos 1999), PHYSICS.md eq. 16-18.

A boundary particle b with unit normal n_b (pointing into the fluid) pushes a fluid particle i
with the acceleration f = n_b P(x) R(y), where y = r_ib . n_b is the normal and
x = |r_ib . t_b| the tangential separation, dp the boundary spacing:
  P(x) = 0.5 (1 + cos(pi x / dp)) for x < dp, else 0   (a partition of unity along the wall)
  R(y) = A (1 - q) / sqrt(q), q = y / dp, for q < 1, else 0.
q is floored at Q_MIN, so a particle that reaches (or crosses) the wall line is pushed back
into the fluid with the largest force rather than released or sent to infinity.
"""
from __future__ import annotations

import jax.numpy as jnp

Q_MIN = 0.01


def repulsion(pairs, normal, params, dp: float):
    """Acceleration from all boundary neighbours, m/s^2, (Nf, 2). normal: (N, 2)."""
    n = normal[pairs.j]
    t = jnp.stack([-n[..., 1], n[..., 0]], axis=-1)
    y = jnp.sum(pairs.r * n, axis=-1)
    x = jnp.abs(jnp.sum(pairs.r * t, axis=-1))
    px = jnp.where(x < dp, 0.5 * (1.0 + jnp.cos(jnp.pi * jnp.minimum(x, dp) / dp)), 0.0)
    q = jnp.clip(y / dp, Q_MIN, 1.0)
    ry = params.wall_A * (1.0 - q) / jnp.sqrt(q)
    mag = jnp.where(pairs.wall, px * ry, 0.0)
    return jnp.sum(mag[..., None] * n, axis=1)
