"""One module per physics term of PHYSICS.md. Every term takes the shared `Pairs` and the
per-particle `Fields` and returns a rate for the fluid rows (Nf, ...)."""
from __future__ import annotations

import dataclasses

import jax


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fields:
    """Per-particle quantities of one rate evaluation, all (N,) over every particle.

    rho density kg/m^3, p pressure Pa (EOS), c sound speed m/s, mass kg per m of depth,
    mu dynamic viscosity Pa s (only the fluid rows are used).
    """

    rho: jax.Array
    p: jax.Array
    c: jax.Array
    mass: jax.Array
    mu: jax.Array
