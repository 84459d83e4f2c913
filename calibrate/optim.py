"""Optimisers in plain JAX (no optax), each an (init, update) pair of pure functions.

Adam (Kingma & Ba 2015) on a scalar loss with its gradient, and Levenberg-Marquardt on a
residual vector with its Jacobian (damped Gauss-Newton; the damping shrinks after an accepted
step and grows after a rejected one, Nielsen's rule of thumb).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class AdamState(NamedTuple):
    step: jnp.ndarray
    m: jnp.ndarray
    v: jnp.ndarray


def _identity(z):
    return z


def adam(lr: float = 0.1, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8,
         project=_identity):
    """init(z) -> state; update(grad, state, z) -> (z_new, state). project(z) maps a step back
    into the feasible set (e.g. a box of bounds)."""

    def init(z):
        return AdamState(jnp.zeros((), jnp.int32), jnp.zeros_like(z), jnp.zeros_like(z))

    def update(grad, state, z):
        k = state.step + 1
        m = b1 * state.m + (1 - b1) * grad
        v = b2 * state.v + (1 - b2) * grad * grad
        mhat, vhat = m / (1 - b1**k), v / (1 - b2**k)
        return project(z - lr * mhat / (jnp.sqrt(vhat) + eps)), AdamState(k, m, v)

    return init, update


class LMState(NamedTuple):
    damping: jnp.ndarray
    nu: jnp.ndarray
    cost: jnp.ndarray  # 0.5 |r|^2 at the last trial point
    predicted: jnp.ndarray  # the Gauss-Newton model's decrease of 0.5 |r|^2 for the last trial


def stalled(state: LMState, cost: float, ftol: float) -> bool:
    """After a rejected trial: True when its model promised to lower the cost by less than ftol
    (relative). More damping only shortens the step and shrinks the promise, so the next trials
    cannot gain ftol either (with an exact or finite-difference J; not with an updated one)."""
    return bool(state.predicted <= ftol * cost)


def levenberg_marquardt(damping: float = 1e-2, project=_identity, max_step: float = 1.0):
    """init(z) -> state; update(r, J, state, z, cost_fn) -> (z_new, state, accepted).

    r (n,) residuals and J (n, p) their Jacobian at z; cost_fn(z) -> 0.5 |r(z)|^2 evaluates a
    trial step (a forward run, no derivatives). project(z): as for adam; the trial step is
    projected, and its predicted decrease taken along the projected step. max_step: the trial
    step is shortened to at most this in every component (in log-space: a factor e^max_step), a
    trust region against Gauss-Newton steps that overshoot on a strongly non-linear rollout
    (measured: the Rondon fit's first steps were rejected until the damping had grown 300x)."""

    def init(z):
        return LMState(jnp.asarray(damping, z.dtype), jnp.asarray(2.0, z.dtype),
                       jnp.asarray(jnp.inf, z.dtype), jnp.asarray(jnp.inf, z.dtype))

    def update(r, J, state, z, cost_fn):
        jtj, g = J.T @ J, J.T @ r
        a = jtj + state.damping * jnp.diag(jnp.diag(jtj) + 1e-12)
        dz = -jnp.linalg.solve(a, g)
        dz = dz * jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(dz)), 1e-30))
        dz = project(z + dz) - z
        # summed as the fit's cost_fn sums (Evaluations._cost): a dot product rounds otherwise
        cost0, cost1 = 0.5 * jnp.sum(r * r), cost_fn(z + dz)
        predicted = -(g @ dz + 0.5 * dz @ jtj @ dz)
        rho = (cost0 - cost1) / jnp.maximum(predicted, 1e-30)
        # a step the bounds cut to nothing is no step, whatever the rounding of cost1 says
        accepted = (rho > 0) & jnp.isfinite(cost1) & jnp.any(dz != 0)
        shrink = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        new = LMState(jnp.where(accepted, state.damping * shrink, state.damping * state.nu),
                      jnp.where(accepted, 2.0, state.nu * 2.0).astype(z.dtype),
                      jnp.asarray(cost1, z.dtype), jnp.asarray(predicted, z.dtype))
        return jnp.where(accepted, z + dz, z), new, accepted

    return init, update
