"""Continuity equation (density rate), PHYSICS.md eq. 12 and eq. 13. Pair expressions
(Nf, K) in kg/m^3/s, summed over the slots by `pairs.reduce_slots`."""
from __future__ import annotations



def single_phase(pairs, f, n_fluid: int, grad_f=None):
    """eq. 12: drho_i/dt = sum_j m_j v_ij . grad_i W_ij. grad_f: the F_ij of the pairs to sum
    over (default the fluid pairs', pairs.f; the walls': pairs.f_wall)."""
    grad_f = pairs.f if grad_f is None else grad_f
    return pairs.gather(f.mass) * grad_f * (pairs.vx * pairs.rx + pairs.vy * pairs.ry)


def two_phase(pairs, f, n_fluid: int, grad_f=None):
    """eq. 13: drho_i/dt = sum_j m_j (rho_i / rho_j) v_ij . grad_i W_ij."""
    ratio = pairs.own(f.rho) / pairs.gather(f.rho)
    return single_phase(pairs, f, n_fluid, grad_f) * ratio
