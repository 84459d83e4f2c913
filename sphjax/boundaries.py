"""The walls' terms: repulsive boundary particles (Monaghan & Kos 1999), PHYSICS.md eq. 16-18,
and, beyond the paper, the boundary particles' pressure (Adami et al. 2012) and their share of
the pressure gradient (eq. 6 / 7: `wall_support`), continuity (eq. 12 / 13: `wall_continuity`)
and laminar viscosity (eq. 10, no-slip: `wall_friction`).


A boundary particle b with unit normal n_b (pointing into the fluid) pushes a fluid particle i
with the acceleration f = n_b P(x) R(y), where y = r_ib . n_b is the normal and
x = |r_ib . t_b| the tangential separation, dp the boundary spacing:
  P(x) = 0.5 (1 + cos(pi x / dp)) for x < dp, else 0   (a partition of unity along the wall)
  R(y) = A (1 - q) / sqrt(q), q = y / dp, for q < 1, else 0.
q is floored at Q_MIN, so a particle that reaches (or crosses) the wall line is pushed back
into the fluid with the largest force rather than released or sent to infinity. P is taken by a
series (`partition`) and R with a reciprocal square root (a cos cost ~7 % of the dam break's
step when it was evaluated on every neighbour slot; the wall terms now run over the wall rows'
boundary neighbours only, neighbors.Neighbors).
"""
from __future__ import annotations

import jax.numpy as jnp

from . import kernels
from . import pairs as pairs_mod
from .physics import continuity, pressure, viscosity

Q_MIN = 0.01
EPS_SUPPORT = 1e-6  # of the kernel's peak W(0), see wall_pressure


def wall_pressure(position, p, rho, idx, *, n_fluid: int, h: float, gravity, rows=None,
                  flat=False):
    """Pressure of each boundary particle b, Pa, (Nb,): Adami, Hu & Adams (2012), their equation 27
    (PHYSICS.md "Beyond the paper: the walls' pressure, continuity and friction"),
    the kernel average of its fluid neighbours plus the hydrostatic correction (static walls),
      p_b = max(0, sum_f (p_f + rho_f g (y_f - y_b)) W_bf / (sum_f W_bf + 1e-6 W(0)))
    (0 with no fluid near).
    idx: the Dense list (N, K), or with rows (B,) (neighbors.Neighbors.wet_rows, the boundary
    rows with a fluid neighbour, padded with N) their fluid neighbours (B, T) (wet_idx): the sum
    then runs over those rows only and every other boundary particle gets 0, as it would.
    sphjax's addition to the paper's walls, see `wall_support`. flat: gathers by
    `pairs.take(..., flat=True)` (a vmapped batch on one device)."""
    n = position.shape[0]
    jb = idx[n_fluid:] if rows is None else idx
    own = slice(n_fluid, None) if rows is None else jnp.minimum(rows, n - 1)
    fluid = jb < n_fluid
    jc = jnp.where(fluid, jb, 0)
    def coord(i, k, column=False):  # position[i, k] ((B, 1) with column); flat: pairs.take
        if flat and not isinstance(i, slice):
            c = pairs_mod.take(position[:, k], i, True)
            return c[:, None] if column else c
        return position[i, None, k] if column else position[i, k]

    rx = coord(own, 0, column=True) - coord(jc, 0)
    ry = coord(own, 1, column=True) - coord(jc, 1)
    q = jnp.sqrt(rx * rx + ry * ry) / h
    w = jnp.where(fluid, kernels.w(q, h), 0.0)
    num = jnp.sum(w * (pairs_mod.take(p, jc, flat) - pairs_mod.take(rho, jc, flat) * gravity * ry),
                  axis=1)
    # EPS_SUPPORT W(0) in the denominator fades p_b to 0 as the last fluid neighbour leaves the
    # support (relative bias 1e-6 otherwise). A bare num / den has the derivative num / den^2,
    # which overflows float32 when one neighbour sits at the support's edge (den ~ 1e-20):
    # measured as NaN Jacobians of the lab case's calibration in float32.
    den = jnp.sum(w, axis=1) + EPS_SUPPORT * kernels.alpha_d(h)
    # Clamped at 0: above a free surface the hydrostatic term turns negative and the wall would
    # suck fluid up along itself (measured: unstable within 0.1 s in the still tank).
    p_b = jnp.maximum(num / den, 0.0)
    if rows is None:
        return p_b
    return jnp.zeros(n - n_fluid, p_b.dtype).at[rows - n_fluid].set(p_b, mode="drop")


def wall_continuity(pairs, f, two_phase: bool = False):
    """Density rate from the boundary neighbours (eq. 12 over the wall rows, eq. 13 with
    two_phase): a particle moving into a wall is compressed by it. Pair expression (Nf, K),
    kg/m^3/s once summed. The boundary particles carry water's rho0 and mass; in eq. 13 only
    their volume m_b / rho_b enters, so a sediment particle is compressed by a wall as by its
    own phase (with eq. 12 it would get m_b = 1000 dp^2 instead of ~1650 dp^2: 0.61x)."""
    form = continuity.two_phase if two_phase else continuity.single_phase
    return form(pairs, f, 0, f_over_r=pairs.f_over_r_wall)


def wall_friction(pairs, f, n_fluid: int, h: float, two_phase: bool = False):
    """No-slip walls: eq. 10 over the boundary neighbours, which move at the wall (gate) velocity
    and take the fluid particle's own viscosity (mu_b = mu_i). Pair expression (x, y), m/s^2.
    Without it the walls are free-slip, and a viscous slump slides over the floor as a plug
    (measured: the Birnbaum suspension reached the far wall in 0.6 s instead of creeping).
    two_phase: the boundary particle also takes the fluid particle's density, with its own volume
    (m_b -> rho_i m_b / rho_b): a mirror of particle i, of either phase (eq. 10's
    4 m_b / (rho_i + rho_b)^2 with water's m_b, rho_b is 0.94x of it for sediment)."""
    walls = dict(f_over_r=pairs.f_over_r_wall, mu_j=pairs.own(f.mu))
    if not two_phase:
        return viscosity.laminar(pairs, f, n_fluid, h, **walls)
    rho_i = pairs.own(f.rho)
    return viscosity.laminar(pairs, f, n_fluid, h, **walls, rho_j=rho_i,
                             mass_j=rho_i * pairs.gather(f.mass) / pairs.gather(f.rho))


def wall_support(pairs, f, n_fluid: int, two_phase: bool = False):
    """Pressure gradient from the boundary particles, pair expression (x, y), m/s^2 (sphjax's
    addition).

    The two boundary rows sit where the missing fluid rows would be; with the pressure of
    `wall_pressure` (and the density the EOS gives it, in f.p and f.rho) they enter eq. 6 as
    ordinary neighbours, -sum_b m_b (p_i/rho_i^2 + p_b/rho_b^2) grad_i W_ib, and `wall_continuity`
    adds them to eq. 12. This restores the kernel support cut by the wall. Measured on the still
    tank (0.5 m, dp 0.025, 2 s): with repulsion alone eq. 6 pushes every wall-adjacent particle
    into the wall with ~2 p / (rho h) and the tank sloshes (E_k ~ 2-15 J/m, mean |v| ~ 0.1 m/s);
    a mirror pressure p_b = p_i, or Adami's p_b without wall continuity, blow up; this form gives
    E_k ~ 0.03 J/m (mean |v| ~ 1 cm/s). The repulsion stays as the paper's guard.

    two_phase: the scene's eq. 7 form, -sum_b m_b (p_i + p_b) / (rho_i rho_b) grad_i W_ib, in which
    only the boundary particle's volume m_b / rho_b enters. The boundary particles carry water's
    rho0 and mass, so in eq. 6's form a sediment particle (rho ~ 1650) was held up 13 % harder
    than by its own phase: the still two-phase tank's bottom sediment row started at +40 m/s^2
    (dp 0.01) instead of the lattice's -0.4 of every other row (tests/physics/test_walls.py).
    """
    if two_phase:
        bracket = pressure.two_phase_bracket(pairs, f)
    else:
        pr = f.p / (f.rho * f.rho)
        bracket = pairs.own(pr) + pairs.gather(pr)
    coef = pairs.shared(-pairs.gather(f.mass) * bracket * pairs.f_over_r_wall)
    return coef * pairs.rx, coef * pairs.ry


def partition(s):
    """P = 0.5 (1 + cos(pi s)) for s in [0, 1], as 0.5 (1 - sin(pi u)), u = s - 1/2, with the sine's
    Taylor series to u^11 in Horner form (6 multiply-adds, no range reduction): the first term
    left out, (pi/2)^13 / 13!, is 5.7e-8 at the ends, float32's round-off of P <= 1.
    tests/unit/test_kernel.py checks it against the cos."""
    v = jnp.pi * (s - 0.5)
    v2 = v * v
    sin = v * (1.0 + v2 * (-1.0 / 6 + v2 * (1.0 / 120 + v2 * (-1.0 / 5040 + v2 * (
        1.0 / 362880 + v2 * (-1.0 / 39916800))))))
    return 0.5 * (1.0 - sin)


def repulsion(pairs, normal, params, dp: float, *, two_sided=None):
    """Acceleration from the boundary neighbours, pair expression (x, y), m/s^2. normal: (N, 2).

    two_sided: (N,) bool or None; such particles (the gate, a thin plate with fluid on both
    sides once lifted) push along +n or -n, whichever side the fluid particle is on."""
    nx, ny = pairs.gather(normal[:, 0]), pairs.gather(normal[:, 1])
    y = pairs.rx * nx + pairs.ry * ny
    x = jnp.abs(pairs.ry * nx - pairs.rx * ny)  # |r . t|, t = (-n_y, n_x)
    if two_sided is not None:
        flip = pairs.gather(two_sided) & (y < 0.0)
        sign = jnp.where(flip, -1.0, 1.0).astype(y.dtype)
        nx, ny, y = sign * nx, sign * ny, sign * y
    px = jnp.where(x < dp, partition(jnp.minimum(x, dp) / dp), 0.0)
    q = jnp.clip(y / dp, Q_MIN, 1.0)
    ry = params.wall_A * (1.0 - q) * jnp.reciprocal(jnp.sqrt(q))
    mag = pairs.shared(jnp.where(pairs.wall, px * ry, 0.0))
    return mag * nx, mag * ny
