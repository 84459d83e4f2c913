"""pairs.shared: the identity, with the same derivatives in every mode, and in a compiled step,
forward or differentiated, the fusion boundary that stores a shared value (and its tangent)
once instead of XLA recomputing it in every consumer."""
import jax
import jax.numpy as jnp
import numpy as np

from sphjax import case, pairs, rollout
from sphjax.step import make_rates, neighbor_search


def _f(x, mark):
    a, b = mark((jnp.sin(x), x * x))  # each reused by two expressions, as a term's coefficient
    return jnp.sum(a * jnp.cos(x) + a * b) + jnp.sum(b * x)


def test_shared_is_the_identity_for_values_and_derivatives(x64):
    x = jnp.linspace(-1.0, 2.0, 7)
    plain = lambda x: _f(x, lambda v: v)
    marked = lambda x: _f(x, pairs.shared)
    np.testing.assert_allclose(marked(x), plain(x), rtol=1e-14)
    np.testing.assert_allclose(jax.grad(marked)(x), jax.grad(plain)(x), rtol=1e-13)
    basis = jnp.eye(7)[:3]  # vmapped tangents, as the fit's forward-mode gradient
    jvp = lambda f: jax.vmap(lambda v: jax.jvp(f, (x,), (v,))[1])(basis)
    np.testing.assert_allclose(jvp(marked), jvp(plain), rtol=1e-13)
    # a batch of points (an ensemble): the cond's predicate is batched, the result the same
    xs = jnp.stack([x, 2 * x, x - 1])
    np.testing.assert_allclose(jax.vmap(jax.grad(marked))(xs), jax.vmap(jax.grad(plain))(xs),
                               rtol=1e-13)
    # a non-finite value passes through unchanged (the predicate never matters)
    y = x.at[0].set(jnp.nan)
    assert np.isnan(float(marked(y))) and np.isnan(np.asarray(jax.grad(marked)(y))[0])
    # an empty array (a neighbour list with no slots) passes through
    empty = jnp.zeros((3, 0))
    assert pairs.shared(empty).shape == (3, 0) and jax.jit(pairs.shared)(empty).shape == (3, 0)


def _lab_rates():
    cfg = case.load("cases/lab_gate.toml", ["dp=0.05"])
    scene, particles, params = case.build(cfg)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    rates = make_rates(scene, particles)
    nf = scene.n_fluid
    y = (state.position[:nf], state.velocity[:nf], state.density[:nf])
    return (lambda p: rates(y, 0.0, p, nbrs)[0]), params


def test_shared_values_are_stored_in_the_forward_and_the_tangent_program():
    f, params = _lab_rates()
    forward = jax.jit(f).lower(params).compile().as_text()
    tangent = jax.jit(lambda p: jax.jvp(f, (p,), (jax.tree.map(jnp.ones_like, p),))
                      ).lower(params).compile().as_text()
    # one boundary per shared value: the fields and the coefficients of pressure, laminar
    # viscosity, XSPH, the velocity gradient, repulsion and the walls' pressure term (7);
    # without them XLA recomputes each in all its consumers
    for program in (forward, tangent):
        assert program.count(" conditional(") >= 7, program.count(" conditional(")


def test_a_vmapped_step_keeps_its_stored_values_and_gathers_by_flat_index():
    """Under a batch's vmap (make_rates with an axis_name, as ensembles and fits make it) the
    stored values stay conditionals (their predicate, the evaluation's time reduced over the
    batch, is the same for every member; a per-member one makes a select and the boundary goes)
    and the gathers are plain ones through one flat index, not (member, index) pairs; each
    member's rates are its own."""
    cfg = case.load("cases/lab_gate.toml", ["dp=0.05"])
    scene, particles, params = case.build(cfg)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    nf, n_b = scene.n_fluid, 3
    shift = 1e-3 * np.random.default_rng(0).normal(size=(n_b, nf, 2))  # members differ
    ys = (state.position[None, :nf] + jnp.asarray(shift, state.position.dtype),
          jnp.stack([state.velocity[:nf]] * n_b), jnp.stack([state.density[:nf]] * n_b))
    lists = jax.tree.map(lambda a: jnp.stack([a] * n_b), nbrs)
    plain = make_rates(scene, particles)
    batched = make_rates(scene, particles, axis_name="b", flat_gathers=True)
    f = jax.jit(jax.vmap(lambda y, nb, t: batched(y, t, params, nb)[0], in_axes=(0, 0, None),
                         axis_name="b"))
    t = jnp.asarray(0.01, state.position.dtype)  # a traced time, as in the step's loop
    program = f.lower(ys, lists, t).compile().as_text()
    assert program.count(" conditional(") >= 7, program.count(" conditional(")
    gathers = [line for line in program.split("\n") if " gather(" in line]
    assert gathers and not any("start_index_map={0,1}" in g for g in gathers)
    # the same rates as the plain rates vmapped (whose selects and pair gathers compute the same)
    # and, to float32 round-off of the large pressure sums, as each member's own call
    vmapped = jax.jit(jax.vmap(lambda y, nb, t: plain(y, t, params, nb)[0], in_axes=(0, 0, None)))
    out, ref = f(ys, lists, t), vmapped(ys, lists, t)
    for b in range(n_b):
        one = plain(jax.tree.map(lambda a: a[b], ys), t, params, nbrs)[0]
        for got, want, own in zip(out, ref, one):
            scale = float(jnp.max(jnp.abs(own))) or 1.0
            np.testing.assert_allclose(got[b], want[b], rtol=1e-6, atol=1e-6 * scale)
            np.testing.assert_allclose(got[b], own, rtol=1e-4, atol=5e-4 * scale)
