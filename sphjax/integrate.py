"""Time integration and time-step bounds. Knows nothing about SPH: `rates(y, t)` returns
(dy/dt, aux) for any pytree y.

Predictor-corrector (Monaghan 1989), PHYSICS.md "Integration":
  y^(n+1/2) = y^n + dt/2 f(y^n)                 (predictor)
  y^(n+1/2) = y^n + dt/2 f(y^(n+1/2), t + dt/2)  (corrector)
  y^(n+1)   = 2 y^(n+1/2) - y^n                  (= y^n + dt f(y^(n+1/2)))
Two rate evaluations per step.

Velocity Verlet with one rate evaluation per step (sphjax's addition, `integrator = "verlet"`),
for y = (x, v, *rest) with dx/dt = v (+ any correction the rates add) and k = f(y) carried from
the previous step (State.rates):
  x^(n+1) = x^n + dt k_x^n + dt^2/2 k_v^n                       (drift, with the last kick)
  y*      = (x^(n+1), v^n + dt k_v^n, rest^n + dt k_rest^n)      (predicted end of the step)
  k^(n+1) = f(y*, t + dt)                                        (the step's one evaluation)
  (v, rest)^(n+1) = (v, rest)^n + dt/2 (k^n + k^(n+1))           (trapezoidal kick)
Second order; for forces of the positions alone it is the symplectic velocity Verlet (stable
for oscillations up to omega dt = 2, where the predictor-corrector's midpoint form is too); the
velocity-dependent terms (viscosity, XSPH) are evaluated at the predicted velocity.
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


def velocity_verlet(rates, y, k, t, dt):
    """One step of the scheme above. y = (x, v, *rest), k = f(y^n) (same structure).
    Returns (y^(n+1), k^(n+1), aux of the evaluation at the end of the step)."""
    x, v, *rest = y
    kx, kv, *krest = k
    x_new = jax.tree.map(lambda a, d1, d2: a + dt * d1 + 0.5 * dt * dt * d2, x, kx, kv)
    pred = (x_new, *jax.tree.map(lambda a, d: a + dt * d, (v, *rest), (kv, *krest)))
    k_new, aux = rates(pred, t + dt)
    kicked = jax.tree.map(lambda a, d0, d1: a + 0.5 * dt * (d0 + d1), (v, *rest), (kv, *krest),
                          tuple(k_new[1:]))
    return (x_new, *kicked), k_new, aux


SCHEMES = ("predictor_corrector", "verlet")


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
