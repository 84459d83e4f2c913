"""XSPH velocity correction (Monaghan 1989), PHYSICS.md eq. 15.

dr_i/dt = v_i + eps sum_j m_j (v_j - v_i) / rhobar_ij W_ij. Pair expression (x, y) of (Nf, K),
the correction term in m/s once summed over the slots.
"""
from __future__ import annotations



def correction(pairs, f, params, n_fluid: int):
    rhobar = 0.5 * (pairs.own(f.rho) + pairs.gather(f.rho))
    coef = pairs.shared(-params.eps_xsph * pairs.gather(f.mass) * pairs.w / rhobar)
    return coef * pairs.vx, coef * pairs.vy
