"""Density diffusion (delta-SPH), PHYSICS.md "Beyond the paper": added to the continuity
equation of fluid particle i, a pair expression (Nf, K) in kg/m^3/s once summed over the slots:

    D_i = 2 delta h c0 sum_j psi_ij (x_ji . grad_i W_ij) / (|x_ji|^2 + 0.01 h^2) V_j

with x_ji = x_j - x_i (so x_ji . grad_i W_ij = -|r_ij|^2 F_ij >= 0: the term diffuses density),
V_j = m_j / rho_j, and
  molteni   psi_ij = rho_j - rho_i                       (Molteni & Colagrossi 2009)
  fourtakas psi_ij = rho_j - rho_i - rho^H_ij,           (Fourtakas et al. 2019, Comput. Fluids 190)
            rho^H_ij = rho0_i ((1 + rho0_i g (y_i - y_j) / B_i)^(1/gamma) - 1), B_i = c0^2 rho0_i / gamma:
            the hydrostatic part of the pair's density difference, so a still tank is not drifted;
            (1 + x)^(1/gamma) - 1 by its binomial series to x^4 (`hydrostatic_ratio`).
Only fluid neighbours enter the sum (wall particles carry the Adami pressure, not a density of
the flow: DualSPHysics likewise applies it between fluid particles), and in a two-phase scene
only neighbours of the same phase: density never diffuses across the water-sediment interface.
delta (Params.delta, 0.1 usual) is a parameter; the scene's `density_diffusion` decides whether
the term is traced at all.
"""
from __future__ import annotations

import jax.numpy as jnp

from .eos import GAMMA
from .viscosity import ETA2

FORMS = ("none", "molteni", "fourtakas")


def hydrostatic_ratio(x):
    """(1 + x)^(1/gamma) - 1 by its binomial series to x^4, in Horner form: 4 multiply-adds per
    pair instead of a pow (an exp and a log). The first term left out is c5 x^5, |c5| = 0.021:
    relative to the leading x / gamma the error is 0.15 x^4, float32's round-off (1.2e-7) at
    |x| = 0.03 and far below it at the x of a flow. Here x = gamma g (y_i - y_j) / c0^2 with
    |y_i - y_j| < 2h, so |x| < 14 g h / c0^2: 0.0055 for h = 0.013 m, c0 = 25 m/s, and under
    0.014 h / H for any c0 >= 10 sqrt(g H) (H the water depth).
    tests/physics/test_density_diffusion.py checks it against the pow."""
    a = 1.0 / GAMMA
    c1, c2 = a, a * (a - 1.0) / 2.0
    c3 = c2 * (a - 2.0) / 3.0
    c4 = c3 * (a - 3.0) / 4.0
    return x * (c1 + x * (c2 + x * (c3 + x * c4)))


def diffusion(form: str, pairs, f, params, n_fluid: int, h: float, *, rho0, same_phase=None):
    """Pair expression of D_i. rho0 (N,) reference densities, same_phase (Nf, K) bool or None
    (single phase)."""
    rho_i, rho_j = pairs.own(f.rho), pairs.gather(f.rho)
    psi = rho_j - rho_i
    if form == "fourtakas":
        # rho0_i g dy / B_i = gamma g dy / c0^2, dy = y_i - y_j = pairs.ry
        x = (GAMMA * params.gravity / (params.c0 * params.c0)) * pairs.ry
        psi = psi - pairs.own(rho0) * hydrostatic_ratio(x)
    elif form != "molteni":
        raise ValueError(f"unknown density diffusion {form!r}; allowed: {', '.join(FORMS)}")
    vol = pairs.gather(f.mass) / rho_j
    coef = -2.0 * params.delta * h * params.c0 * pairs.r2 * pairs.f_over_r / (pairs.r2 + ETA2 * h * h)
    term = coef * psi * vol
    return term if same_phase is None else jnp.where(same_phase, term, 0.0)
