"""Tait equation of state (Monaghan), PHYSICS.md eq. 14.

p = B ((rho / rho0)^gamma - 1),  B = c0^2 rho0 / gamma,  gamma = 7.
Sound speed c = sqrt(dp/drho) = c0 (rho / rho0)^((gamma - 1) / 2).
"""
from __future__ import annotations


GAMMA = 7.0


def pressure(rho, rho0, c0):
    """Pa, from density rho and reference density rho0 (kg/m^3), c0 in m/s."""
    b = c0 * c0 * rho0 / GAMMA
    return b * ((rho / rho0) ** GAMMA - 1.0)


def sound_speed(rho, rho0, c0):
    """Local speed of sound, m/s."""
    return c0 * (rho / rho0) ** (0.5 * (GAMMA - 1.0))


def density(p, rho0, c0):
    """Inverse of `pressure`: the density at which the EOS gives pressure p."""
    b = c0 * c0 * rho0 / GAMMA
    return rho0 * (1.0 + p / b) ** (1.0 / GAMMA)
