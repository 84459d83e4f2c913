"""Array pytrees: `State` (what evolves), `Params` (what calibration and ensembles vary),
and the integer phase codes stored in `/phase` of every output file."""
from __future__ import annotations

import dataclasses
import enum

import jax


class Phase(enum.IntEnum):
    """Particle phase codes (also written to HDF5 `/phase`)."""

    WATER = 0
    SEDIMENT = 1
    WALL = 2  # fixed repulsive boundary particle (Monaghan & Kos 1999)
    GATE = 3  # moving repulsive boundary particle (lifted gate)


def _pytree(cls):
    """Frozen dataclass whose every field is a pytree leaf (an array or None)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    return jax.tree_util.register_dataclass(cls, data_fields=names, meta_fields=[])


@_pytree
class State:
    """Evolving particle state. N = all particles (fluid first, then boundary).

    position (N, 2) m, velocity (N, 2) m/s, density (N,) kg/m^3, time () s.
    Boundary rows of velocity are the wall/gate velocity; their density stays rho0.
    active (N,) bool: false for a fluid particle taken out of the computation (it left the tank
    or its density range, outran c0 or went non-finite; step.py parks it inside the search box
    and pairs.py masks it out of every term). None: the step never excludes (all active).
    rates: the last rate evaluation (dr/dt, dv/dt, drho/dt of the fluid rows), carried by the
    one-evaluation schemes (integrate.velocity_verlet); None for the predictor-corrector.
    """

    position: jax.Array
    velocity: jax.Array
    density: jax.Array
    time: jax.Array
    active: jax.Array | None = None
    rates: tuple | None = None

    def replace(self, **kw) -> "State":
        return dataclasses.replace(self, **kw)


@_pytree
class Params:
    """Differentiable / ensemble-able parameters (scalars, any float dtype).

    c0        numerical speed of sound at rho0, m/s (Tait EOS, eq. 14)
    alpha     Monaghan artificial viscosity coefficient (eq. 8-9), -
    beta      quadratic artificial viscosity coefficient (eq. 21's beta), -
    eps_xsph  XSPH coefficient (eq. 15), -
    mu_water  dynamic viscosity of water, Pa s (laminar term, eq. 10)
    gravity   magnitude of gravity (acts along -y), m/s^2
    wall_A    Monaghan-Kos repulsion strength A (eq. 18), m/s^2
    mu_B, tau_B, mu_max   sediment Bingham viscosity Pa s, yield stress Pa, viscosity cap Pa s
    mu_0, cross_K, cross_m   Cross law (eq. 25): zero-shear viscosity Pa s, K s, exponent m
    hb_K, hb_n, hb_m      Herschel-Bulkley-Papanastasiou: consistency Pa s^n, index n, m_reg s
    gate_speed            upward speed of the gate, m/s
    delta                 density-diffusion coefficient (delta-SPH), - (0.1 usual)
    (a field the scene does not use is carried but never read: it costs nothing)
    """

    c0: jax.Array
    alpha: jax.Array
    beta: jax.Array
    eps_xsph: jax.Array
    mu_water: jax.Array
    gravity: jax.Array
    wall_A: jax.Array
    mu_B: jax.Array
    tau_B: jax.Array
    mu_max: jax.Array
    mu_0: jax.Array
    cross_K: jax.Array
    cross_m: jax.Array
    hb_K: jax.Array
    hb_n: jax.Array
    hb_m: jax.Array
    gate_speed: jax.Array
    delta: jax.Array

    def replace(self, **kw) -> "Params":
        return dataclasses.replace(self, **kw)
