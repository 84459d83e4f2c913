"""One module per physics term of PHYSICS.md. Every term takes the shared `Pairs` and the
per-particle `Fields` (the argument `f` of every term: f.rho, f.p, ...; the kernel's F_ij is
`pairs.f_over_r`) and returns a rate for the fluid rows (Nf, ...)."""
from __future__ import annotations

import dataclasses

import jax

from .eos import GAMMA


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fields:
    """Per-particle quantities of one rate evaluation, all (N,) over every particle.

    rho density kg/m^3, p pressure Pa (EOS), c sound speed m/s, mass kg per m of depth,
    mu dynamic viscosity Pa s (only the fluid rows are used). rho0: the reference density when
    every particle shares it (a one-phase scene; static), else None: then a neighbour's sound
    speed and pressure are computed in its slot from its density (`neighbour_c`,
    `neighbour_pr`) instead of gathered, a gather per slot saved for a few multiplications.
    """

    rho: jax.Array
    p: jax.Array
    c: jax.Array
    mass: jax.Array
    mu: jax.Array
    rho0: float | None = dataclasses.field(default=None, metadata=dict(static=True))


def neighbour_c(pairs, f, c0):
    """c_j (Nf, K): c0 (rho_j / rho0)^3 in the slot (eos.sound_speed) when f.rho0 is set, else
    the gathered f.c (gamma = 7: (gamma - 1) / 2 = 3)."""
    if f.rho0 is None:
        return pairs.gather(f.c)
    x = pairs.gather(f.rho) / f.rho0
    return c0 * (x * x * x)


def neighbour_pr(pairs, f, c0):
    """p_j / rho_j^2 (Nf, K), the neighbour's share of eq. 6's bracket: with f.rho0 set,
    p_j = B ((rho_j / rho0)^gamma - 1) in the slot (eos.pressure, gamma = 7 by multiplications)
    from the gathered rho_j, else the gathered f.p / f.rho^2. A boundary particle's density is
    eos.density of its (Adami) pressure, so the first is its pressure to float round-off.
    (The EOS, eq. 14, written out here: one-phase scenes take this path, not eos.pressure.)"""
    if f.rho0 is None:
        return pairs.gather(f.p / (f.rho * f.rho))
    rho_j = pairs.gather(f.rho)
    x = rho_j / f.rho0
    x2 = x * x
    return (c0 * c0 * f.rho0 / GAMMA) * (x2 * x2 * x2 * x - 1.0) / (rho_j * rho_j)


assert GAMMA == 7.0  # neighbour_c and neighbour_pr spell out its powers
