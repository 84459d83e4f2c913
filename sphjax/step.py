"""`make_step(scene, particles)` -> pure `step(state, params, nbrs) -> (state, nbrs, diag)`.

This is the only place where the terms of PHYSICS.md are assembled; the scene's flags decide
which are traced (a single-phase scene traces no rheology, no gate). Rates are computed for the
fluid rows; boundary rows follow their prescribed motion (walls fixed, the gate lifted).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from . import boundaries, integrate, pairs as pairs_mod
from .neighbors import SUBLISTS, NeighborSearch
from .physics import (Fields, continuity, density_diffusion, eos, pressure, rheology,
                      viscosity, xsph)
from .state import Phase, State

CONTINUITY = {"eq12": continuity.single_phase, "eq13": continuity.two_phase}
PRESSURE = {"eq6": pressure.single_phase, "eq7": pressure.two_phase}


def neighbor_search(scene) -> NeighborSearch:
    return NeighborSearch(origin=scene.origin, box=scene.box, cutoff=scene.cutoff,
                          skin=scene.skin, capacity_multiplier=scene.capacity_multiplier,
                          n_fluid=scene.n_fluid)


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


def _shared(a):
    """The one value of a per-particle array when every particle has it (a float), else None."""
    a = np.asarray(a)
    return float(a[0]) if np.all(a == a[0]) else None


def make_rates(scene, particles, boundary_motion=None, axis_name=None, flat_gathers=False):
    """rates(y, t, params, nbrs) for y = (position, velocity, density) of the fluid rows ->
    ((dr/dt, dv/dt, drho/dt), aux). nbrs: the neighbour list (neighbors.Neighbors; with its
    compact sub-lists the wall terms and the walls' pressure run over the rows that need them,
    else over every row's slots: the same rates to round-off at ~1.3x the cost).

    Every fluid-pair term contributes its pair expression and all of them are summed over the
    neighbour slots in one pass (`pairs.reduce_slots`); the wall terms (repulsion, the walls'
    pressure, continuity and friction) in a pass over the wall rows, added to theirs. The
    velocity gradient of the rheology and the boundary pressure need their own passes first.
    boundary_motion: the scene's `make_boundary_motion` (built here when not given).
    axis_name: the vmapped axis of a batch (make_step's): `pairs.shared`'s conditionals then
    take their predicate from the evaluation's time reduced over the batch, the same for every
    member, so that they stay conditionals under vmap (the lab case's fit batch at dp 0.02: a
    batch of 3 cost 6x one run when they became selects). flat_gathers: the batch's gathers by
    one flat index (pairs.take; a batch on one device)."""
    nf, h, dp = scene.n_fluid, scene.h, scene.dp
    dtype = jnp.dtype(scene.precision)
    # A value every particle shares (one phase, one dp) is kept as a scalar: no pair term gathers
    # the mass then, and c_j, p_j are computed in the slot from rho_j (physics.Fields.rho0).
    mass_shared, rho0_shared = _shared(particles.mass), _shared(particles.rho0)
    mass = jnp.asarray(particles.mass if mass_shared is None else mass_shared, dtype)
    rho0 = jnp.asarray(particles.rho0, dtype)
    normal = jnp.asarray(particles.normal, dtype)
    two_sided = jnp.asarray(particles.phase == Phase.GATE) if scene.gate else None
    sediment = jnp.asarray(particles.phase[:nf] == Phase.SEDIMENT)
    phase = jnp.asarray(particles.phase)
    boundary_motion = boundary_motion or make_boundary_motion(scene, particles)
    wall_rho = rho0[nf:]
    cont = CONTINUITY[scene.continuity]
    press = PRESSURE[scene.pressure]
    diffusion = scene.density_diffusion != "none"
    # the walls' terms in the scene's own forms (boundaries.wall_support, wall_continuity)
    eq7, eq13 = scene.pressure == "eq7", scene.continuity == "eq13"

    def rates(y, t, params, nbrs):
        idx = nbrs.idx
        wall_rows, wall_idx, wet_rows, wet_idx = (getattr(nbrs, a, None) for a in (
            "wall_rows", "wall_idx", "wet_rows", "wet_idx"))
        pos_f, vel_f, rho_f = y
        wall_pos, wall_vel = boundary_motion(t, params)
        pos = jnp.concatenate([pos_f, wall_pos])
        vel = jnp.concatenate([vel_f, wall_vel])
        rho = jnp.concatenate([rho_f, wall_rho])
        key = None if axis_name is None else jax.lax.pmax(jax.lax.stop_gradient(
            jnp.asarray(t, pos.dtype)), axis_name)
        # shared by every pass below
        pr = pairs_mod.build(pos, vel, idx, n_fluid=nf, h=h, key=key, flat=flat_gathers)
        p = eos.pressure(rho, rho0, params.c0)
        if scene.wall_pressure:
            wet = wet_rows is not None  # the boundary rows with fluid near, or all of them
            p_wall = boundaries.wall_pressure(pos, p, rho, wet_idx if wet else idx, n_fluid=nf,
                                              h=h, gravity=params.gravity, rows=wet_rows,
                                              flat=flat_gathers)
            p = jnp.concatenate([p[:nf], p_wall])
            rho = jnp.concatenate([rho_f, eos.density(p_wall, wall_rho, params.c0)])
        f = Fields(rho=rho, p=p, c=eos.sound_speed(rho, rho0, params.c0), mass=mass, mu=None,
                   rho0=rho0_shared)
        if scene.laminar_viscosity:
            mu_f = jnp.full_like(rho_f, params.mu_water)
            if scene.sediment_law is not None:  # its own pass: every pair term needs mu_j
                with jax.named_scope("rheology"):
                    gdot = rheology.shear_rate(rheology.velocity_gradient(pr, f, nf))
                    mu_s = rheology.effective_viscosity(scene.sediment_law, gdot, params)
                mu_f = jnp.where(sediment, mu_s, mu_f)
            f = Fields(rho=rho, p=p, c=f.c, mass=mass, rho0=rho0_shared,
                       mu=jnp.concatenate([mu_f, jnp.full_like(wall_rho, params.mu_water)]))

        f = pr.shared(f)  # gathered into every slot: computed once (pairs.shared)
        # every term's pair expression, one reduction per rate
        m = viscosity.m_ij(pr, h)
        pi = viscosity.artificial(pr, f, params, m, nf) if scene.artificial_viscosity else None
        lam, walls = scene.laminar_viscosity, scene.wall_pressure
        if diffusion:
            same = (pr.own(phase) == pr.gather(phase)) if scene.sediment_law else None
            with jax.named_scope("density_diffusion"):
                diffused = density_diffusion.diffusion(scene.density_diffusion, pr, f, params, nf,
                                                       h, rho0=rho0, same_phase=same)
        def wall_terms(pw):  # the boundary neighbours' pair expressions: (acc, drho)
            return (pairs_mod.add(
                        boundaries.repulsion(pw, normal, params, dp, two_sided=two_sided),
                        boundaries.wall_support(pw, f, nf, two_phase=eq7) if walls else None,
                        boundaries.wall_friction(pw, f, nf, h, two_phase=eq7)
                        if walls and lam else None),
                    boundaries.wall_continuity(pw, f, two_phase=eq13) if walls else None)

        # on every row's slots without wall rows; else a pass of their own (below)
        wall_acc, wall_drho = wall_terms(pr) if wall_rows is None else (None, None)
        acc, drho, corr = pairs_mod.reduce_slots(
            pairs_mod.add(press(pr, f, pi, nf, c0=params.c0),
                          viscosity.laminar(pr, f, nf, h) if lam else None, wall_acc),
            pairs_mod.add(cont(pr, f, nf), wall_drho, diffused if diffusion else None),
            xsph.correction(pr, f, params, nf) if scene.xsph else None)
        if wall_rows is not None:
            with jax.named_scope("walls"):
                pw = pairs_mod.build_wall(pos, vel, (wall_pos, wall_vel), wall_idx, wall_rows,
                                          n_fluid=nf, h=h, key=key, flat=flat_gathers)
                wall_acc, wall_drho = pairs_mod.reduce_slots(*wall_terms(pw))
            acc = tuple(a.at[wall_rows].add(b, mode="drop") for a, b in zip(acc, wall_acc))
            if wall_drho is not None:
                drho = drho.at[wall_rows].add(wall_drho, mode="drop")
        acc = jnp.stack([acc[0], acc[1] - params.gravity], axis=-1)  # eq. 5: the sums + g
        drdt = vel_f + jnp.stack(corr, axis=-1) if scene.xsph else vel_f
        max_m = jnp.max(jnp.abs(m), initial=0.0)

        aux = dict(
            max_accel=jnp.max(jnp.linalg.norm(acc, axis=-1)),
            max_c=jnp.max(f.c[:nf]),
            max_m=max_m,
            min_rho_over_mu=jnp.min(rho_f / f.mu[:nf]) if f.mu is not None else jnp.inf,
        )
        return (drdt, acc, drho), aux

    return rates


def make_step(scene, particles, *, axis_name=None):
    """Pure step: (State, Params, NeighborList) -> (State, NeighborList, diag).

    axis_name: set when the step runs under `jax.vmap(..., axis_name=axis_name)` (ensembles):
    the neighbour lists of the batch are then rebuilt together (NeighborSearch.update), and the
    rates keep their stored values under vmap and gather by one flat index (make_rates,
    pairs.take): forward evaluation only, each device's members of a batch under its own vmap
    (sphjax.ensemble and calibrate/spread.py run a batch over several devices in a shard_map).

    The scene's `integrator` picks the scheme (integrate.py): "predictor_corrector" (the
    paper's, two rate evaluations) or "verlet" (one; the state carries the last rates, see
    `prime`). With `state.active` set (rollout.initial_state), a fluid particle that goes bad
    is excluded (parked, masked out) instead of stopping the run.

    diag: dt_bound () the stable step of eq. 19-21; bad () bool, some active fluid particle is
    non-finite, faster than c0, its density left [0.5, 1.5] rho0, or it left the tank (excluding:
    it is then excluded and the run goes on); first_bad () its index. Excluding, also
    newly_excluded (Nf,) bool and excluded_where, a dict of (Nf,) arrays x, y, speed, rho_ratio
    at the moment of exclusion (before parking).
    """
    nf, dt = scene.n_fluid, scene.dt
    boundary_motion = make_boundary_motion(scene, particles)
    rates = make_rates(scene, particles, boundary_motion, axis_name,
                       flat_gathers=axis_name is not None)
    search = neighbor_search(scene)
    rho0_f = jnp.asarray(particles.rho0[:nf], jnp.dtype(scene.precision))
    park = parking_positions(scene)

    def step(state: State, params, nbrs):
        state = prime(state, params, nbrs)  # only a lone call's: rollouts prime before the scan
        entering = None
        if state.active is not None:  # a state the step did not make (edited, resumed)
            state, entering = _park_non_finite(state, nf, park, rho0_f)
        nbrs = saved_indices(search.update(state.position, nbrs, axis_name))
        active = state.active
        y = (state.position[:nf], state.velocity[:nf], state.density[:nf])
        f = lambda yy, t: rates(yy, t, params, nbrs)
        if scene.integrator == "verlet":
            y, k, aux = integrate.velocity_verlet(f, y, state.rates, state.time, dt)
        else:
            (y, aux), k = integrate.predictor_corrector(f, y, state.time, dt), None
        pos_f, vel_f, rho_f = y
        bad = _bad(pos_f, vel_f, rho_f / rho0_f, params.c0,
                   tank=scene.tank, dp=scene.dp)
        if active is not None:
            bad = (bad & active[:nf]) | entering  # newly excluded this step
            where = dict(x=pos_f[:, 0], y=pos_f[:, 1], speed=jnp.linalg.norm(vel_f, axis=-1),
                         rho_ratio=rho_f / rho0_f)
            where = {k: jnp.where(entering, jnp.nan, a) for k, a in where.items()}
            active = active.at[:nf].set(active[:nf] & ~bad)
            # parked, held still at rho0 (their own rates are discarded)
            pos_f, vel_f, rho_f, k = _parked(~active[:nf], pos_f, vel_f, rho_f, k, park, rho0_f)
        t_new = state.time + dt
        if scene.gate:
            wall_pos, wall_vel = boundary_motion(t_new, params)
            pos, vel = jnp.concatenate([pos_f, wall_pos]), jnp.concatenate([vel_f, wall_vel])
        else:
            pos, vel = state.position.at[:nf].set(pos_f), state.velocity.at[:nf].set(vel_f)
        new = state.replace(position=pos, velocity=vel, active=active, rates=k,
                            density=state.density.at[:nf].set(rho_f), time=t_new)
        dt_bound = integrate.step_bound(scene.h, alpha=params.alpha, beta=params.beta,
                                        cfl=scene.cfl, **aux)
        diag = dict(dt_bound=dt_bound, bad=jnp.any(bad),
                    first_bad=jnp.argmax(bad).astype(jnp.int32))
        if active is not None:
            diag.update(newly_excluded=bad, excluded_where=where)
        return new, nbrs, diag

    def prime(state: State, params, nbrs, *, fresh: bool = False):
        """The state with `rates` filled by one evaluation at t^n (the one-evaluation schemes
        carry it); unchanged for the predictor-corrector. fresh: nbrs was allocated at
        state.position (rollouts, ensembles and fits prime the list they have just allocated),
        so its update would rebuild nothing and is left out: its rebuild branch is not
        compiled (the lab case's first evaluation 2.0 -> 0.8 s) nor, under vmap, run."""
        if scene.integrator != "verlet" or state.rates is not None:
            return state
        if not fresh:
            nbrs = search.update(state.position, nbrs)  # the list of these positions
        y = (state.position[:nf], state.velocity[:nf], state.density[:nf])
        k, _ = rates(y, state.time, params, nbrs)
        return state.replace(rates=k)

    step.prime = prime
    step.dt = dt  # scan_steps keeps the time as t0 + k dt with it
    return step


def _park_non_finite(state: State, nf: int, park, rho0_f):
    """(state, entering (Nf,) bool): an active fluid particle that enters the step non-finite
    (a state this step did not make: edited, resumed from a damaged carry) parked and made
    inactive before any neighbour sees it, as if excluded at the end of the last step. A
    finite state passes unchanged, bit for bit."""
    pos, vel, rho = state.position[:nf], state.velocity[:nf], state.density[:nf]
    finite = jnp.all(jnp.isfinite(pos), -1) & jnp.all(jnp.isfinite(vel), -1) & jnp.isfinite(rho)
    entering = state.active[:nf] & ~finite
    pos, vel, rho, rates = _parked(entering, pos, vel, rho, state.rates, park, rho0_f)
    return state.replace(
        position=state.position.at[:nf].set(pos), velocity=state.velocity.at[:nf].set(vel),
        density=state.density.at[:nf].set(rho), rates=rates,
        active=state.active.at[:nf].set(state.active[:nf] & finite)), entering


def _parked(out, pos_f, vel_f, rho_f, rates, park, rho0_f):
    """The fluid rows `out` (Nf,) parked (step.parking_positions), at rest, at rho0, their
    carried rates zero; the others as they are."""
    pos_f = jnp.where(out[:, None], park, pos_f)
    vel_f = jnp.where(out[:, None], 0.0, vel_f)
    rho_f = jnp.where(out, rho0_f, rho_f)
    if rates is not None:
        rates = tuple(jnp.where(out.reshape((-1,) + (1,) * (a.ndim - 1)), 0.0, a) for a in rates)
    return pos_f, vel_f, rho_f, rates


NEIGHBORS = "neighbors"  # the name of the list's indices for a checkpoint policy (rollout.py)


def saved_indices(nbrs):
    """The list with its index arrays named NEIGHBORS (jax.ad_checkpoint.checkpoint_name): a
    checkpointed step that saves them does not rebuild the list again in the backward pass."""
    named = {k: checkpoint_name(getattr(nbrs, k), NEIGHBORS)
             for k in ("idx",) + SUBLISTS if getattr(nbrs, k, None) is not None}
    return dataclasses.replace(nbrs, **named)


def parking_positions(scene):
    """(Nf, 2) where each excluded fluid particle is parked: 3h above the tank's top, inside the
    search box (case.py gives the box PARKING = 4h above the tank), so that no fluid or wall
    particle (all below the top: higher is excluded) comes within the support 2h plus the skin:
    a parked particle needs no mask in the pair terms. A distinct x for each particle
    (golden-ratio sequence over the tank's length) keeps them from crowding one cell."""
    dtype = jnp.dtype(scene.precision)
    length, height = scene.tank
    frac = np.mod(np.arange(scene.n_fluid) * 0.6180339887498949, 1.0)
    x = frac * length
    y = np.full(scene.n_fluid, height + 3.0 * scene.h)
    return jnp.asarray(np.stack([x, y], 1), dtype)


def _bad(pos_f, vel_f, ratio, c0, *, tank, dp):
    """(Nf,) bool: non-finite, faster than c0, density outside [0.5, 1.5] rho0, or outside the
    tank (`inside_tank`)."""
    speed = jnp.linalg.norm(vel_f, axis=-1)
    ok = jnp.all(jnp.isfinite(pos_f), axis=-1) & (speed < c0) & (ratio > 0.5) & (ratio < 1.5)
    return ~(ok & inside_tank(pos_f[:, 0], pos_f[:, 1], tank, dp))


def inside_tank(x, y, tank, dp):
    """x, y (arrays or floats) within the tank (length, height), m, or outside it by at most
    dp/2 through a wall or the floor (the walls' own spacing); any height above the top is out."""
    return (x > -0.5 * dp) & (x < tank[0] + 0.5 * dp) & (y > -0.5 * dp) & (y < tank[1])
