"""Continuity equation (density rate), PHYSICS.md eq. 12 and eq. 13. Units kg/m^3/s."""
from __future__ import annotations

import jax.numpy as jnp


def single_phase(pairs, f, n_fluid: int):
    """eq. 12: drho_i/dt = sum_j m_j v_ij . grad_i W_ij."""
    vdotg = jnp.sum(pairs.v * pairs.gradw, axis=-1)
    return jnp.sum(f.mass[pairs.j] * vdotg, axis=1)


def two_phase(pairs, f, n_fluid: int):
    """eq. 13: drho_i/dt = sum_j m_j (rho_i / rho_j) v_ij . grad_i W_ij."""
    vdotg = jnp.sum(pairs.v * pairs.gradw, axis=-1)
    ratio = f.rho[:n_fluid, None] / f.rho[pairs.j]
    return jnp.sum(f.mass[pairs.j] * ratio * vdotg, axis=1)
