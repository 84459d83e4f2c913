"""Observables of a particle state (jnp; usable inside jit and under grad).

Each takes fluid positions `pos` (Nf, 2) and returns a scalar or a small array.
"""
from __future__ import annotations

import jax.numpy as jnp


def front(pos, dp: float):
    """Surge-front position, m: the largest x of any fluid particle plus dp/2 (the particle's
    own half width, so that the initial front equals the column width)."""
    return jnp.max(pos[:, 0]) + 0.5 * dp


def column_height(pos, dp: float, *, x_wall: float = 0.0, band: float | None = None):
    """Residual column height at the wall, m: highest fluid particle (+ dp/2) within `band`
    (default 2 dp) of the wall x_wall."""
    band = 2.0 * dp if band is None else band
    near = jnp.abs(pos[:, 0] - x_wall) < band
    return jnp.max(jnp.where(near, pos[:, 1], -jnp.inf)) + 0.5 * dp


def kinetic_energy(vel, mass):
    """eq. 27: E_k = sum_i 0.5 m_i |v_i|^2, J per m of depth."""
    return 0.5 * jnp.sum(mass * jnp.sum(vel * vel, axis=-1))


def relative_rms(exact, simulated):
    """eq. 26: sqrt(mean(((A_exact - A_sph) / A_exact)^2))."""
    exact = jnp.asarray(exact)
    return jnp.sqrt(jnp.mean(((exact - simulated) / exact) ** 2))
