"""XSPH velocity correction (Monaghan 1989), PHYSICS.md eq. 15.

dr_i/dt = v_i + eps sum_j m_j (v_j - v_i) / rhobar_ij W_ij. Returns the correction term, m/s, (Nf, 2).
"""
from __future__ import annotations

import jax.numpy as jnp


def correction(pairs, f, params, n_fluid: int):
    rhobar = 0.5 * (f.rho[:n_fluid, None] + f.rho[pairs.j])
    coef = f.mass[pairs.j] * pairs.w / rhobar
    return -params.eps_xsph * jnp.sum(coef[..., None] * pairs.v, axis=1)
