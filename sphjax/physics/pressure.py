"""Pressure gradient (with the artificial-viscosity term Pi_ij inside the bracket),
PHYSICS.md eq. 6 (single phase) and eq. 7 (two phase). Pair expressions (x, y) of (Nf, K),
m/s^2 once summed over the slots.

`pi` is Pi_ij (Nf, K) from viscosity.artificial, or None when artificial viscosity is off;
`c0` (Params.c0) lets a one-phase scene compute p_j in the slot (physics.neighbour_pr).
"""
from __future__ import annotations

from . import neighbour_pr


def _apply(pairs, f, bracket):
    """-m_j bracket grad_i W_ij = -m_j bracket F_ij r_ij."""
    coef = pairs.shared(-pairs.gather(f.mass) * bracket * pairs.f_over_r)
    return coef * pairs.rx, coef * pairs.ry


def single_phase(pairs, f, pi, n_fluid: int, c0=None):
    """eq. 6: -sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2 + Pi_ij) grad_i W_ij."""
    bracket = pairs.own(f.p / (f.rho * f.rho)) + neighbour_pr(pairs, f, c0)
    return _apply(pairs, f, bracket if pi is None else bracket + pi)


def two_phase(pairs, f, pi, n_fluid: int, c0=None):
    """eq. 7: -sum_j m_j ((p_i + p_j) / (rho_i rho_j) + Pi_ij) grad_i W_ij."""
    bracket = two_phase_bracket(pairs, f)
    return _apply(pairs, f, bracket if pi is None else bracket + pi)


def two_phase_bracket(pairs, f):
    """eq. 7's (p_i + p_j) / (rho_i rho_j), (Nf, K) (the walls' too: boundaries.wall_support)."""
    return (pairs.own(f.p) + pairs.gather(f.p)) / (pairs.own(f.rho) * pairs.gather(f.rho))
