"""Pressure gradient (with the artificial-viscosity term Pi_ij inside the bracket),
PHYSICS.md eq. 6 (single phase) and eq. 7 (two phase). Acceleration, m/s^2, (Nf, 2).

`pi` is Pi_ij (Nf, K) from viscosity.artificial, or None when artificial viscosity is off.
"""
from __future__ import annotations

import jax.numpy as jnp


def _apply(pairs, f, bracket):
    return -jnp.sum((f.mass[pairs.j] * bracket)[..., None] * pairs.gradw, axis=1)


def single_phase(pairs, f, pi, n_fluid: int):
    """eq. 6: -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij."""
    pi_i = (f.p / (f.rho * f.rho))[:n_fluid, None]
    bracket = pi_i + (f.p / (f.rho * f.rho))[pairs.j]
    return _apply(pairs, f, bracket if pi is None else bracket + pi)


def two_phase(pairs, f, pi, n_fluid: int):
    """eq. 7: -sum_j m_j ((p_i + p_j) / (rho_i rho_j) + Pi_ij) grad_i W_ij."""
    bracket = (f.p[:n_fluid, None] + f.p[pairs.j]) / (f.rho[:n_fluid, None] * f.rho[pairs.j])
    return _apply(pairs, f, bracket if pi is None else bracket + pi)
