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
  x*      = x^n + dt k_x^n + dt^2/2 k_v^n                       (drift, with the last kick)
  y*      = (x*, v* = v^n + dt k_v^n, rest^n + dt k_rest^n)      (predicted end of the step)
  k*      = f(y*, t + dt)                                        (the step's one evaluation)
  (v, rest)^(n+1) = (v, rest)^n + dt/2 (k^n + k*)                (trapezoidal kick)
  c^(n+1) = k*_x - v*                     (the correction to dx/dt = v + c: XSPH's, or zero)
  x^(n+1) = x* + dt/2 (c^(n+1) - c^n)                            (c by the trapezoidal rule)
  k^(n+1) = (v^(n+1) + c^(n+1), k*_v, k*_rest)                   (carried to the next step)
Second order, also in c; for forces of the positions alone it is the symplectic velocity Verlet:
an oscillation up to omega dt = 2 keeps its amplitude, which the predictor-corrector's explicit
midpoint grows by ~(omega dt)^4/8 a step (tests/unit/test_integrate.py). The velocity-dependent
terms (viscosity, XSPH's correction) are evaluated at the predicted velocity v*.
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
    # dx/dt = v + c (c: XSPH's correction, or none). c enters by the trapezoidal rule too: the
    # drift took c^n, the positions get dt/2 (c^(n+1) - c^n) after the evaluation (second order;
    # with c^n alone it would be first). The next drift moves with the kicked velocity v^(n+1)
    # and c^(n+1), which was evaluated at the predicted velocity v*.
    c_old = jax.tree.map(lambda d, a: d - a, kx, v)
    c_new = jax.tree.map(lambda d, a: d - a, k_new[0], pred[1])
    x_new = jax.tree.map(lambda a, c0, c1: a + 0.5 * dt * (c1 - c0), x_new, c_old, c_new)
    kx_new = jax.tree.map(lambda a, c: a + c, kicked[0], c_new)
    return (x_new, *kicked), (kx_new, *k_new[1:]), aux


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
