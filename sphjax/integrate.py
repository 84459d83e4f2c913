"""Time integration and time-step bounds. Knows nothing about SPH: `rates(y, t)` returns
(dy/dt, aux) for any pytree y.

Predictor-corrector (Monaghan 1989), PHYSICS.md "Integration":
  y^(n+1/2) = y^n + dt/2 f(y^n)                 (predictor)
  y^(n+1/2) = y^n + dt/2 f(y^(n+1/2), t + dt/2)  (corrector)
  y^(n+1)   = 2 y^(n+1/2) - y^n                  (= y^n + dt f(y^(n+1/2)))
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def predictor_corrector(rates, y, t, dt):
    """One step. Returns (y^(n+1), aux of the rate evaluation at t^n)."""
    k0, aux = rates(y, t)
    y_half = jax.tree.map(lambda a, k: a + 0.5 * dt * k, y, k0)
    k1, _ = rates(y_half, t + 0.5 * dt)
    y_corr = jax.tree.map(lambda a, k: a + 0.5 * dt * k, y, k1)
    return jax.tree.map(lambda yc, a: 2.0 * yc - a, y_corr, y), aux


def step_bound(h, *, max_accel, max_c, max_m, min_rho_over_mu, alpha, beta, cfl):
    """Largest stable dt, PHYSICS.md eq. 19-21 (corrected) plus the viscous limit.

    dt_f  = sqrt(h / max|f_i|)                      (the paper prints h/|f|: not a time)
    dt_cv = h / max_i (c_i + 0.6 (alpha c_i + beta max_j |M_ij|))
    dt_v  = 0.125 h^2 min(rho / mu)
    dt    = min(cfl * min(dt_f, dt_cv), dt_v), cfl = 0.25 in the paper.
    Works on floats (host) and on traced arrays (inside the step).
    """
    sqrt = math.sqrt if isinstance(max_accel, float) else jnp.sqrt
    dt_f = sqrt(h / max_accel)
    dt_cv = h / (max_c + 0.6 * (alpha * max_c + beta * max_m))
    dt_v = 0.125 * h * h * min_rho_over_mu
    lo = min if isinstance(max_accel, float) else jnp.minimum
    return lo(cfl * lo(dt_f, dt_cv), dt_v)
