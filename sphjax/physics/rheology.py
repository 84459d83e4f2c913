"""Sediment rheology, PHYSICS.md eq. 22-25: shear rate from the SPH velocity gradient and the
effective viscosity mu_eff(gdot) of each law, all finite and differentiable at gdot = 0 and
capped at mu_max.

Laws (`sediment.law`):
  newtonian      mu = mu_B
  bingham        mu = mu_B + tau_B / (gdot + tau_B / (mu_max - mu_B))   (regularised eq. 23:
                 -> mu_B + tau_B / gdot for large gdot, exactly mu_max at rest)
  cross          mu = mu_inf + (mu_0 - mu_inf) / (1 + (K gdot)^m), mu_inf = mu_B (eq. 25)
  bingham_cross  the paper's combination (after Shao & Lo 2003), corrected: cross with
                 mu_0 = 1000 mu_B, K = mu_0 / tau_B, m = 1:
                 mu = (mu_0 + mu_B K gdot) / (1 + K gdot)
  hbp            Herschel-Bulkley-Papanastasiou: mu = K_hb gdot^(n-1) + tau_B (1 - exp(-m_reg gdot)) / gdot
every law then min(mu, mu_max).
"""
from __future__ import annotations

import jax.numpy as jnp


LAWS = ("newtonian", "bingham", "cross", "bingham_cross", "hbp")
GDOT_FLOOR = 1e-6  # 1/s: keeps gdot^(n-1) finite for shear-thinning HB at rest


def velocity_gradient(pairs, f, n_fluid: int):
    """grad v_i = sum_j (m_j / rho_j) (v_j - v_i) (x) grad_i W_ij over fluid neighbours, 1/s:
    PHYSICS.md eq. 1-3's gradient (with its sign correction) in the difference form.

    Returns L (Nf, 2, 2) with L[a, b] = d v_a / d x_b (its own reduction over the slots: the
    viscosity it gives enters the other terms' pair expressions)."""
    c = pairs.shared(-pairs.gather(f.mass / f.rho) * pairs.f_over_r)
    cu, cv = c * pairs.vx, c * pairs.vy
    ux, uy, vx, vy = (jnp.sum(e, axis=1) for e in (cu * pairs.rx, cu * pairs.ry, cv * pairs.rx, cv * pairs.ry))
    return jnp.stack([jnp.stack([ux, uy], -1), jnp.stack([vx, vy], -1)], -2)


def shear_rate(grad_v):
    """eq. 24: gdot = sqrt(2 u_x^2 + 2 v_y^2 + (u_y + v_x)^2), with a zero gradient at rest."""
    ux, uy = grad_v[:, 0, 0], grad_v[:, 0, 1]
    vx, vy = grad_v[:, 1, 0], grad_v[:, 1, 1]
    s = 2.0 * ux * ux + 2.0 * vy * vy + (uy + vx) ** 2
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def _safe_div_expm1(gdot, m):
    """(1 - exp(-m gdot)) / gdot, -> m at gdot = 0 (double where)."""
    pos = gdot > 0
    g = jnp.where(pos, gdot, 1.0)
    return jnp.where(pos, -jnp.expm1(-m * g) / g, m)


def effective_viscosity(law: str, gdot, params):
    """mu_eff(gdot), Pa s, for `law` with parameters from Params; capped at params.mu_max."""
    mu_b, tau_b, cap = params.mu_B, params.tau_B, params.mu_max
    if law == "newtonian":
        mu = jnp.full_like(gdot, mu_b)
    elif law == "bingham":
        mu = mu_b + tau_b / (gdot + tau_b / (cap - mu_b))
    elif law == "cross":
        kg = params.cross_K * gdot
        pos = kg > 0
        kgm = jnp.where(pos, jnp.where(pos, kg, 1.0) ** params.cross_m, 0.0)
        mu = mu_b + (params.mu_0 - mu_b) / (1.0 + kgm)
    elif law == "bingham_cross":
        mu0 = 1000.0 * mu_b
        k = mu0 / tau_b
        mu = (mu0 + mu_b * k * gdot) / (1.0 + k * gdot)
    elif law == "hbp":
        g = jnp.maximum(gdot, GDOT_FLOOR)
        mu = params.hb_K * g ** (params.hb_n - 1.0) + tau_b * _safe_div_expm1(gdot, params.hb_m)
    else:
        raise ValueError(f"unknown rheology law {law!r}; allowed: {', '.join(LAWS)}")
    return jnp.minimum(mu, cap)
