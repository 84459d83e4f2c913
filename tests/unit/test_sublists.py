"""The wall terms and the walls' pressure run over the neighbour list's compact sub-lists (the
fluid rows near a wall, the boundary rows near fluid; neighbors.Neighbors): the rates must be
those of the sums over every row's slots, term for term, for a single-phase dam break and for
the two-phase lab case with its gate lifting."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import case, rollout
from sphjax.neighbors import without_sublists
from sphjax.step import make_rates, neighbor_search


@pytest.mark.parametrize("name, overrides", [
    ("dam_break", ["dp=0.05"]),
    ("lab_gate", []),  # dp 0.01: at 0.02 most rows touch a wall and it has no sub-lists
])
def test_rates_over_the_sublists_equal_the_rates_over_every_slot(x64, name, overrides):
    cfg = case.load(name, overrides + ['precision="float64"'])
    scene, particles, params = case.build(cfg)
    state = rollout.initial_state(scene, particles)
    nf = scene.n_fluid
    rng = np.random.default_rng(4)
    vel = np.asarray(state.velocity).copy()
    vel[:nf] += 0.3 * rng.normal(size=(nf, 2))  # every term non-zero
    rho = np.asarray(state.density).copy()
    rho[:nf] *= 1.0 + 0.003 * rng.normal(size=nf)
    nbrs = neighbor_search(scene).allocate(state.position)
    plain = without_sublists(nbrs)
    assert nbrs.wall_rows is not None and np.sum(np.asarray(nbrs.wall_rows) < nf) > 10
    rates = make_rates(scene, particles)
    y = (state.position[:nf], jnp.asarray(vel[:nf]), jnp.asarray(rho[:nf]))
    t = 0.05  # the lab case's gate is then 5 cm up: moving boundary rows
    (dr, dv, drho), _ = jax.jit(rates)(y, t, params, nbrs)
    (dr0, dv0, drho0), _ = jax.jit(rates)(y, t, params, plain)
    for got, want in ((dr, dr0), (dv, dv0), (drho, drho0)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0,
                                   atol=1e-12 * float(np.max(np.abs(want))))


def test_the_rates_tangent_over_the_sublists_follows_moving_walls(x64):
    """The wall pass reads its boundary neighbours' positions and velocities from the walls' own
    arrays (pairs.build_wall's `boundary`), so that their tangent is zero unless the walls'
    motion depends on what is differentiated: along the gate speed (the gate's rows move with it)
    and a fluid velocity direction at once, the rates' derivative over the sub-lists must be that
    over every slot, and the gate speed's part must reach the wall pass (not be cut)."""
    cfg = case.load("lab_gate", ['precision="float64"'])
    scene, particles, params = case.build(cfg)
    state = rollout.initial_state(scene, particles)
    nf = scene.n_fluid
    nbrs = neighbor_search(scene).allocate(state.position)
    plain = without_sublists(nbrs)
    rates = make_rates(scene, particles)
    y = (state.position[:nf], state.velocity[:nf], state.density[:nf])
    rng = np.random.default_rng(5)
    dy = (jnp.zeros_like(y[0]), jnp.asarray(0.1 * rng.normal(size=(nf, 2))), jnp.zeros_like(y[2]))
    zero = jax.tree.map(jnp.zeros_like, params)
    t = 0.05

    def tangent(nb, dparams, dy):
        return jax.jit(lambda y, p: jax.jvp(lambda y, p: rates(y, t, p, nb)[0], (y, p),
                                            (dy, dparams))[1])(y, params)
    along_gate = zero.replace(gate_speed=jnp.ones_like(params.gate_speed))
    got, want = tangent(nbrs, along_gate, dy), tangent(plain, along_gate, dy)
    for g, w in zip(got, want):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=0,
                                   atol=1e-11 * float(np.max(np.abs(w))))
    gate_part = tangent(nbrs, along_gate, jax.tree.map(jnp.zeros_like, dy))[1]
    assert float(np.max(np.abs(np.asarray(gate_part)))) > 0.0  # the moving gate pushes the fluid
