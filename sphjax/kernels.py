"""Wendland C2 kernel in 2D (PHYSICS.md eq. 4), support radius 2h.

W(q, h) = aD (1 - q/2)^4 (2q + 1), q = r/h, aD = 7 / (4 pi h^2).
dW/dr  = -(aD / h) 5 q (1 - q/2)^3.
The gradient is returned as F = (dW/dr) / r, so that grad_i W_ij = r_ij * F: F is finite at
r = 0 (F(0) = -5 aD / h^2), which keeps self/padding pairs free of 0/0 in values and gradients.
"""
from __future__ import annotations

import math

import jax.numpy as jnp

SUPPORT = 2.0  # kernel support in units of h


def alpha_d(h: float) -> float:
    """2D normalisation aD = 7 / (4 pi h^2), 1/m^2."""
    return 7.0 / (4.0 * math.pi * h * h)


def w(q, h: float):
    """Kernel value W(q h, h), 1/m^2; zero for q >= 2."""
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return alpha_d(h) * s**4 * (2.0 * q + 1.0)


def dw(q, h: float):
    """Radial derivative dW/dr, 1/m^3; zero for q >= 2."""
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return -(alpha_d(h) / h) * 5.0 * q * s**3


def f_over_r(q, h: float):
    """(dW/dr) / r, 1/m^4, finite at q = 0; grad_i W_ij = r_ij * f_over_r."""
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return -(alpha_d(h) / (h * h)) * 5.0 * s**3
