"""Observables of a particle state (jnp; usable inside jit and under grad).

Each takes fluid positions `pos` (Nf, 2) and returns a scalar or a small array. A NaN
position (an excluded particle, as `io.read_run` returns it) counts for nothing.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def front(pos, dp: float, mask=None):
    """Surge-front position, m: the largest x of any fluid particle (of those where `mask` is
    True) plus dp/2 (the particle's own half width, so that the initial front equals the column
    width). Differentiable almost everywhere (through the foremost particle).

    (A soft maximum, (1/k) log sum exp(k x) with k = 1/dp, was used for fits until it was
    measured to lead this front by a median 1.2 dp on the Birnbaum slump, a bias a fit absorbs
    into the rheology.)"""
    x = pos[:, 0] if mask is None else jnp.where(mask, pos[:, 0], -jnp.inf)
    x = jnp.where(jnp.isnan(x), -jnp.inf, x)  # an excluded particle (NaN in io.read_run)
    return jnp.max(x) + 0.5 * dp


def column_height(pos, dp: float, *, x_wall: float = 0.0, band: float | None = None):
    """Residual column height at the wall, m: highest fluid particle (+ dp/2) within `band`
    (default 2 dp) of the wall x_wall."""
    band = 2.0 * dp if band is None else band
    near = jnp.abs(pos[:, 0] - x_wall) < band
    return jnp.max(jnp.where(near, pos[:, 1], -jnp.inf)) + 0.5 * dp


def kinetic_energy(vel, mass):
    """eq. 27: E_k = sum_i 0.5 m_i |v_i|^2, J per m of depth."""
    return 0.5 * jnp.sum(mass * jnp.sum(vel * vel, axis=-1))


def relative_rms(exact, simulated):
    """eq. 26: sqrt(mean(((A_exact - A_sph) / A_exact)^2)). Two NumPy arrays give a float, in
    their precision (the errors against the data, on the host: sphjax.data, plot); anything else
    a JAX scalar (traceable). The fit's loss is eq. 26 with weights: calibrate/evaluate.py."""
    if isinstance(exact, np.ndarray) and isinstance(simulated, np.ndarray):
        return float(np.sqrt(np.mean(((exact - simulated) / exact) ** 2)))
    exact = jnp.asarray(exact)
    return jnp.sqrt(jnp.mean(((exact - simulated) / exact) ** 2))


# --------------------------------------------------------------------------- two-phase
# Smooth column integrals. With w1 a normalised 1D bump of half-width b (biweight,
# w1(s) = 15/(16 b) (1 - (s/b)^2)^2 for |s| < b), the column thickness of a set S of particles at
# station x0 is  H_S(x0) = sum_{i in S} V_i w1(x_i - x0),  V_i = m_i / rho_i (area per particle):
# the integral over y of S's area fraction, smoothed over +-b in x. It is differentiable in every
# particle position (jax.grad gives a meaningful answer) and equals the surface height of a layer
# that rests on the floor without voids. b = 2h by default. Within b of the back wall (x = 0)
# the bump is divided by its part inside the fluid, so the wall does not halve the reading.

def _w1(s, b):
    u = 1.0 - (s / b) ** 2
    u = jnp.where(u > 0.0, u, 0.0)  # 0 outside the bump, and for a NaN (excluded) position
    return 15.0 / (16.0 * b) * u * u


def _w1_cdf(u):
    """int_{-1}^{u} of the unit biweight, u clipped to [-1, 1]."""
    u = jnp.clip(u, -1.0, 1.0)
    return 0.5 + 15.0 / 16.0 * (u - 2.0 * u ** 3 / 3.0 + u ** 5 / 5.0)


def column_thickness(pos, volume, mask, x0, b, walls=(0.0, jnp.inf)):
    """H_S(x0) for the particles where mask is True; x0 scalar or (S,) stations, m.

    Near a wall (x = walls[0] or walls[1]) part of the bump lies outside the fluid; dividing by
    the part inside keeps a layer of uniform thickness at its thickness up to the wall (without
    it a station at the wall reads half the layer)."""
    x0 = jnp.atleast_1d(jnp.asarray(x0, pos.dtype))
    w = _w1(pos[None, :, 0] - x0[:, None], b)
    inside = _w1_cdf((walls[1] - x0) / b) - _w1_cdf((walls[0] - x0) / b)
    return jnp.sum(jnp.where(mask[None, :], volume[None, :] * w, 0.0), axis=1) / inside


def sediment_height(pos, volume, sediment, x0, b, walls=(0.0, jnp.inf)):
    """Sediment surface height at stations x0, m (smooth definition above)."""
    return column_thickness(pos, volume, sediment, x0, b, walls)


def free_surface_height(pos, volume, fluid, x0, b, walls=(0.0, jnp.inf)):
    """Free-surface height (water over sediment) at stations x0, m: the thickness of all fluid."""
    return column_thickness(pos, volume, fluid, x0, b, walls)


def naive_sediment_height(pos, sediment, x0, dp: float):
    """Highest sediment particle within dp of x0, + dp/2 (the non-smooth reference), m."""
    x0 = jnp.atleast_1d(jnp.asarray(x0, pos.dtype))
    near = (jnp.abs(pos[None, :, 0] - x0[:, None]) < dp) & sediment[None, :]
    return jnp.max(jnp.where(near, pos[None, :, 1], -jnp.inf), axis=1) + 0.5 * dp


def kinetic_energy_by_phase(vel, mass, phase, codes):
    """eq. 27 per phase code in `codes`, J/m, (len(codes),)."""
    e = 0.5 * mass * jnp.sum(vel * vel, axis=-1)
    return jnp.stack([jnp.sum(jnp.where(phase == c, e, 0.0)) for c in codes])
