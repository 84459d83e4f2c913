"""Viscous terms: Monaghan (1992) artificial viscosity, PHYSICS.md eq. 8-9, and the laminar
(Morris 1997 / Cummins & Rudman 1999) term, eq. 10."""
from __future__ import annotations

import jax.numpy as jnp

ETA2 = 0.01  # the 0.01 h^2 that keeps 1/|r|^2 finite


def m_ij(pairs, h: float):
    """M_ij = h v_ij . r_ij / (|r_ij|^2 + 0.01 h^2), m/s, (Nf, K); zero outside the support."""
    vr = jnp.sum(pairs.v * pairs.r, axis=-1)
    return jnp.where(pairs.fluid, h * vr / (pairs.r2 + ETA2 * h * h), 0.0)


def artificial(pairs, f, params, m, n_fluid: int):
    """Pi_ij = (-alpha cbar M + beta M^2) / rhobar when v_ij . r_ij < 0, else 0; m^2/s^2/(kg/m^3).

    (beta = 0 by default, which is the paper's eq. 9; beta is Monaghan's quadratic term.)
    """
    cbar = 0.5 * (f.c[:n_fluid, None] + f.c[pairs.j])
    rhobar = 0.5 * (f.rho[:n_fluid, None] + f.rho[pairs.j])
    pi = (-params.alpha * cbar * m + params.beta * m * m) / rhobar
    return jnp.where(m < 0.0, pi, 0.0)


def laminar(pairs, f, n_fluid: int, h: float, *, gradw=None, mu_j=None):
    """eq. 10: sum_j 4 m_j (mu_i + mu_j) (r_ij . grad_i W_ij) / ((rho_i + rho_j)^2 (|r_ij|^2 + 0.01 h^2)) v_ij.

    Acceleration, m/s^2, (Nf, 2). gradw: the pair gradients to sum over (default the fluid
    pairs'); mu_j: (Nf, K) neighbour viscosities (default mu of the neighbour).
    """
    gradw = pairs.gradw if gradw is None else gradw
    rg = jnp.sum(pairs.r * gradw, axis=-1)
    mu = f.mu[:n_fluid, None] + (f.mu[pairs.j] if mu_j is None else mu_j)
    rho = f.rho[:n_fluid, None] + f.rho[pairs.j]
    coef = 4.0 * f.mass[pairs.j] * mu * rg / (rho * rho * (pairs.r2 + ETA2 * h * h))
    return jnp.sum(coef[..., None] * pairs.v, axis=1)
