"""`make_step(scene, particles)` -> pure `step(state, params, nbrs) -> (state, nbrs, diag)`.

This is the only place where the terms of PHYSICS.md are assembled; the scene's flags decide
which are traced (a single-phase scene traces no rheology, no gate). Rates are computed for the
fluid rows; boundary rows follow their prescribed motion (walls fixed, the gate lifted).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from . import boundaries, integrate, pairs as pairs_mod
from .neighbors import NeighborSearch
from .physics import Fields, continuity, eos, pressure, rheology, viscosity, xsph
from .state import Phase, State

CONTINUITY = {"eq12": continuity.single_phase, "eq13": continuity.two_phase}
PRESSURE = {"eq6": pressure.single_phase, "eq7": pressure.two_phase}


def neighbor_search(scene) -> NeighborSearch:
    return NeighborSearch(origin=scene.origin, box=scene.box, cutoff=scene.cutoff,
                          skin=scene.skin, capacity_multiplier=scene.capacity_multiplier)


def make_boundary_motion(scene, particles):
    """(t, params) -> (position, velocity) of the boundary rows: walls fixed, the gate moved
    upward at params.gate_speed from t = 0 (PHYSICS.md "Gate")."""
    nf = scene.n_fluid
    dtype = jnp.dtype(scene.precision)
    pos0 = jnp.asarray(particles.position[nf:], dtype)
    vel0 = jnp.asarray(particles.velocity[nf:], dtype)
    if not scene.gate:
        return lambda t, params: (pos0, vel0)
    up = jnp.asarray(np.stack([np.zeros(len(pos0)), particles.phase[nf:] == Phase.GATE], 1), dtype)

    def motion(t, params):
        return pos0 + up * (params.gate_speed * t), vel0 + up * params.gate_speed

    return motion


def make_rates(scene, particles, boundary_motion=None):
    """rates(y, t, params, idx) for y = (position, velocity, density) of the fluid rows.

    boundary_motion: the scene's `make_boundary_motion` (built here when not given)."""
    nf, h, dp = scene.n_fluid, scene.h, scene.dp
    dtype = jnp.dtype(scene.precision)
    mass = jnp.asarray(particles.mass, dtype)
    rho0 = jnp.asarray(particles.rho0, dtype)
    normal = jnp.asarray(particles.normal, dtype)
    two_sided = jnp.asarray(particles.phase == Phase.GATE) if scene.gate else None
    sediment = jnp.asarray(particles.phase[:nf] == Phase.SEDIMENT)
    boundary_motion = boundary_motion or make_boundary_motion(scene, particles)
    wall_rho = rho0[nf:]
    cont = CONTINUITY[scene.continuity]
    press = PRESSURE[scene.pressure]

    def rates(y, t, params, idx):
        pos_f, vel_f, rho_f = y
        wall_pos, wall_vel = boundary_motion(t, params)
        pos = jnp.concatenate([pos_f, wall_pos])
        vel = jnp.concatenate([vel_f, wall_vel])
        rho = jnp.concatenate([rho_f, wall_rho])
        pr = pairs_mod.build(pos, vel, idx, n_fluid=nf, h=h)
        p = eos.pressure(rho, rho0, params.c0)
        if scene.wall_pressure:
            p_wall = boundaries.wall_pressure(pos, p, rho, idx, n_fluid=nf, h=h,
                                              gravity=params.gravity)
            p = jnp.concatenate([p[:nf], p_wall])
            rho = jnp.concatenate([rho_f, eos.density(p_wall, wall_rho, params.c0)])
        f = Fields(rho=rho, p=p, c=eos.sound_speed(rho, rho0, params.c0), mass=mass, mu=None)
        if scene.laminar_viscosity:
            mu_f = jnp.full_like(rho_f, params.mu_water)
            if scene.sediment_law is not None:
                gdot = rheology.shear_rate(rheology.velocity_gradient(pr, f, nf))
                mu_s = rheology.effective_viscosity(scene.sediment_law, gdot, params)
                mu_f = jnp.where(sediment, mu_s, mu_f)
            f = Fields(rho=rho, p=p, c=f.c, mass=mass,
                       mu=jnp.concatenate([mu_f, jnp.full_like(wall_rho, params.mu_water)]))

        drho = cont(pr, f, nf)
        m = viscosity.m_ij(pr, h)
        pi = viscosity.artificial(pr, f, params, m, nf) if scene.artificial_viscosity else None
        acc = press(pr, f, pi, nf)
        if scene.laminar_viscosity:
            acc = acc + viscosity.laminar(pr, f, nf, h)
        acc = acc + boundaries.repulsion(pr, normal, params, dp, two_sided=two_sided)
        if scene.wall_pressure:
            acc = acc + boundaries.wall_support(pr, f, nf)
            if scene.laminar_viscosity:
                acc = acc + boundaries.wall_friction(pr, f, nf, h)
            drho = drho + boundaries.wall_continuity(pr, f)
        acc = acc.at[:, 1].add(-params.gravity)
        drdt = vel_f + xsph.correction(pr, f, params, nf) if scene.xsph else vel_f

        aux = dict(
            max_accel=jnp.max(jnp.linalg.norm(acc, axis=-1)),
            max_c=jnp.max(f.c[:nf]),
            max_m=jnp.max(jnp.abs(m), initial=0.0),
            min_rho_over_mu=jnp.min(rho_f / f.mu[:nf]) if f.mu is not None else jnp.inf,
        )
        return (drdt, acc, drho), aux

    return rates


def make_step(scene, particles, *, axis_name=None):
    """Pure step: (State, Params, NeighborList) -> (State, NeighborList, diag).

    axis_name: set when the step runs under `jax.vmap(..., axis_name=axis_name)` (ensembles):
    the neighbour lists of the batch are then rebuilt together (NeighborSearch.update).

    diag: dt_bound () the stable step of eq. 19-21 at t^n; bad () bool, some fluid particle is
    non-finite, faster than c0, or its density left [0.5, 1.5] rho0; first_bad () its index.
    """
    nf, dt = scene.n_fluid, scene.dt
    boundary_motion = make_boundary_motion(scene, particles)
    rates = make_rates(scene, particles, boundary_motion)
    search = neighbor_search(scene)
    rho0_f = jnp.asarray(particles.rho0[:nf], jnp.dtype(scene.precision))

    def step(state: State, params, nbrs):
        nbrs = search.update(state.position, nbrs, axis_name)
        y = (state.position[:nf], state.velocity[:nf], state.density[:nf])
        y, aux = integrate.predictor_corrector(
            lambda yy, t: rates(yy, t, params, nbrs.idx), y, state.time, dt)
        pos_f, vel_f, rho_f = y
        t_new = state.time + dt
        if scene.gate:
            wall_pos, wall_vel = boundary_motion(t_new, params)
            pos, vel = jnp.concatenate([pos_f, wall_pos]), jnp.concatenate([vel_f, wall_vel])
        else:
            pos, vel = state.position.at[:nf].set(pos_f), state.velocity.at[:nf].set(vel_f)
        new = state.replace(position=pos, velocity=vel,
                            density=state.density.at[:nf].set(rho_f), time=t_new)
        dt_bound = integrate.step_bound(scene.h, alpha=params.alpha, beta=params.beta,
                                        cfl=scene.cfl, **aux)
        speed = jnp.linalg.norm(vel_f, axis=-1)
        ratio = rho_f / rho0_f
        bad = ~(jnp.all(jnp.isfinite(pos_f), axis=-1) & (speed < params.c0)
                & (ratio > 0.5) & (ratio < 1.5))
        diag = dict(dt_bound=dt_bound, bad=jnp.any(bad), first_bad=jnp.argmax(bad).astype(jnp.int32))
        return new, nbrs, diag

    return step
