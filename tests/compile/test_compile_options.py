"""sphjax's programs are compiled with its XLA options (sphjax.compile_options): no YNNPACK
fusion in a rollout's chunk, where jax.jit's defaults put the slot sums into YNNPACK's
fusions, and the same step to float32 round-off either way."""
import jax
import numpy as np

from sphjax import case, rollout
from sphjax.step import make_step, neighbor_search

YNN = "__ynn_fusion"  # the fusion kind of XLA:CPU's YNNPACK fusions in compiled HLO text


def _chunk(name, dp, n_steps):
    """(scene, rollout.make_chunk of n_steps, its arguments at t = 0) of a shipped case."""
    scene, particles, params = case.build(case.load(name, [f"dp={dp}"]))
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    return scene, rollout.make_chunk(step, n_steps), (step.prime(state, params, nbrs), params, nbrs)


def test_rollout_chunk_compiles_without_ynnpack_fusions_that_plain_jit_makes():
    # dam break dp 0.04 (1,250 fluid particles): large enough for XLA:CPU's YNNPACK reductions
    scene, ours, (state, params, nbrs) = _chunk("dam_break", 0.04, 5)
    plain = jax.jit(ours.__wrapped__)  # the same function under jax.jit's defaults
    args = (state, params, nbrs)
    assert YNN in plain.lower(*args).compile().as_text()  # else the option has nothing to do
    assert YNN not in ours.lower(*args).compile().as_text()
    a, b = ours(*args)[0], plain(*args)[0]
    for x, y, scale in ((a.position, b.position, scene.dp), (a.velocity, b.velocity, 1.0),
                        (a.density, b.density, 1000.0)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-5 * scale)


def test_a_chunk_traced_inside_another_program_is_plain_jit():
    """JAX lets only a top-level jit carry compiler options: sphjax's jitted functions called
    inside a user's own trace (make_jaxpr, jit, grad) run as plain jits there."""
    scene, chunk, (state, params, nbrs) = _chunk("still_tank", 0.05, 2)
    alone = chunk(state, params, nbrs)[0]
    inside = jax.jit(lambda s: chunk(s, params, nbrs)[0])(state)
    assert jax.make_jaxpr(lambda s: chunk(s, params, nbrs))(state).eqns  # traced, no error
    np.testing.assert_allclose(np.asarray(inside.position), np.asarray(alone.position),
                               rtol=0, atol=1e-6 * scene.dp)
