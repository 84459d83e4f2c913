"""Viscous terms: Monaghan (1992) artificial viscosity, PHYSICS.md eq. 8-9, and the laminar
(Morris 1997 / Cummins & Rudman 1999) term, eq. 10. Pair expressions over the slots (Nf, K)."""
from __future__ import annotations

import jax.numpy as jnp

from . import neighbour_c


ETA2 = 0.01  # the 0.01 h^2 that keeps 1/|r|^2 finite


def m_ij(pairs, h: float):
    """M_ij = h v_ij . r_ij / (|r_ij|^2 + 0.01 h^2), m/s, (Nf, K); zero outside the support."""
    vr = pairs.vx * pairs.rx + pairs.vy * pairs.ry
    return jnp.where(pairs.fluid, h * vr / (pairs.r2 + ETA2 * h * h), 0.0)


def artificial(pairs, f, params, m, n_fluid: int):
    """Pi_ij = (-alpha cbar M + beta M^2) / rhobar when v_ij . r_ij < 0, else 0; m^2/s^2/(kg/m^3).

    (beta = 0 by default, which is the paper's eq. 9; beta is Monaghan's quadratic term.)
    """
    cbar = 0.5 * (pairs.own(f.c) + neighbour_c(pairs, f, params.c0))
    rhobar = 0.5 * (pairs.own(f.rho) + pairs.gather(f.rho))
    pi = (-params.alpha * cbar * m + params.beta * m * m) / rhobar
    return jnp.where(m < 0.0, pi, 0.0)


def laminar(pairs, f, n_fluid: int, h: float, *, f_over_r=None, mu_j=None, rho_j=None,
            mass_j=None):
    """eq. 10: 4 m_j (mu_i + mu_j) (r_ij . grad_i W_ij) / ((rho_i + rho_j)^2 (|r_ij|^2 + 0.01 h^2)) v_ij.

    Pair expression (x, y), m/s^2 once summed. f_over_r: the F_ij of the pairs to sum over
    (default the fluid pairs', pairs.f_over_r); mu_j, rho_j, mass_j: (Nf, K) neighbour values in
    place of the gathered ones (the walls' friction, boundaries.wall_friction)."""
    f_over_r = pairs.f_over_r if f_over_r is None else f_over_r
    rg = pairs.r2 * f_over_r  # r_ij . grad_i W_ij = |r_ij|^2 F_ij
    mu = pairs.own(f.mu) + (pairs.gather(f.mu) if mu_j is None else mu_j)
    rho = pairs.own(f.rho) + (pairs.gather(f.rho) if rho_j is None else rho_j)
    mass = pairs.gather(f.mass) if mass_j is None else mass_j
    coef = pairs.shared(4.0 * mass * mu * rg
                            / (rho * rho * (pairs.r2 + ETA2 * h * h)))
    return coef * pairs.vx, coef * pairs.vy
