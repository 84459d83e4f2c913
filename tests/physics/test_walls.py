"""The walls in a two-phase scene act on a sediment particle as its own phase would: its wall
terms (support, continuity, friction) are written in the scene's eq. 7 / eq. 13 forms, in which
the boundary particles' water density and mass enter only as their volume. Rates at t = 0 of
the still two-phase tank (water over a sediment bed on the floor), coarse dp."""
import dataclasses

import numpy as np
import pytest

from sphjax import case, rollout
from sphjax import step as step_mod

DP = 0.025


def _rates(over, velocity=(0.0, 0.0)):
    """(drho/dt, acceleration) of the inner bottom row and the inner third row of fluid, with
    every fluid particle moving at `velocity` (the walls at rest)."""
    cfg = case.load("still_tank_two_phase", [f"dp={DP}", "precision='float64'", *over])
    scene, particles, params = case.build(cfg)
    nf = scene.n_fluid
    vel = particles.velocity.copy()
    vel[:nf] = velocity
    particles = dataclasses.replace(particles, velocity=vel)
    state = rollout.initial_state(scene, particles)
    nbrs = step_mod.neighbor_search(scene).allocate(state.position)
    rates = step_mod.make_rates(scene, particles)
    (_, acc, drho), _ = rates((state.position[:nf], state.velocity[:nf], state.density[:nf]),
                              0.0, params, nbrs)
    x, y = particles.position[:nf, 0], particles.position[:nf, 1]
    inner = (x > 3 * DP) & (x < cfg["tank.length"] - 3 * DP)
    rows = [inner & np.isclose(y, (k + 0.5) * DP) for k in (0, 2)]
    rho = np.asarray(state.density[:nf])
    return [(np.asarray(drho)[r], np.asarray(acc)[r], rho[r]) for r in rows]


@pytest.fixture
def x64_rates(x64):
    return _rates


def test_the_floor_holds_a_sediment_bed_up_as_its_own_phase_would(x64_rates):
    (_, acc0, _), (_, acc2, _) = x64_rates([])
    # eq. 6's form with water's walls: +17 m/s^2 on the bottom row here (+40 at dp 0.01)
    assert abs(acc0[:, 1].mean() - acc2[:, 1].mean()) < 0.5, (acc0[:, 1].mean(), acc2[:, 1].mean())


@pytest.mark.parametrize("velocity", [(0.0, -0.01), (0.01, 0.0)], ids=["into_the_floor", "along_it"])
def test_a_wall_compresses_and_drags_a_sediment_particle_as_a_water_one(x64_rates, velocity):
    """The bed's bottom row moving into the floor (continuity) or along it (friction), as
    sediment (rho0 1650) and as the same bed at rho0 1000: the wall's density rate per unit
    density and its friction force per unit volume (rho a) are the same. Moving minus resting
    leaves only the walls' velocity terms (a uniform velocity has no fluid-pair terms)."""
    out = {}
    for rho0 in (1650.0, 1000.0):
        over = [f"sediment.rho0={rho0}"]
        (d_move, a_move, rho), _ = x64_rates(over, velocity)
        (d_rest, a_rest, _), _ = x64_rates(over)
        out[rho0] = ((d_move - d_rest) / rho).mean(), (rho[:, None] * (a_move - a_rest)).mean(0)
    (d_s, f_s), (d_w, f_w) = out[1650.0], out[1000.0]
    if velocity[1]:
        assert d_w > 0  # compressed by the floor
        np.testing.assert_allclose(d_s, d_w, rtol=1e-2)  # eq. 12's form gave 0.61x
    else:
        assert f_w[0] < 0  # dragged back by the floor
        np.testing.assert_allclose(f_s[0], f_w[0], rtol=1e-2)  # eq. 10's own form gave 0.94x
