"""Continuity equation (density rate), PHYSICS.md eq. 12 and eq. 13. Pair expressions
(Nf, K) in kg/m^3/s, summed over the slots by `pairs.reduce_slots`."""
from __future__ import annotations



def single_phase(pairs, f, n_fluid: int, f_over_r=None):
    """eq. 12: drho_i/dt = sum_j m_j v_ij . grad_i W_ij. f_over_r: the F_ij of the pairs to sum
    over (default the fluid pairs', pairs.f_over_r; the walls': pairs.f_over_r_wall)."""
    f_over_r = pairs.f_over_r if f_over_r is None else f_over_r
    return pairs.gather(f.mass) * f_over_r * (pairs.vx * pairs.rx + pairs.vy * pairs.ry)


def two_phase(pairs, f, n_fluid: int, f_over_r=None):
    """eq. 13: drho_i/dt = sum_j m_j (rho_i / rho_j) v_ij . grad_i W_ij."""
    ratio = pairs.own(f.rho) / pairs.gather(f.rho)
    return single_phase(pairs, f, n_fluid, f_over_r) * ratio
