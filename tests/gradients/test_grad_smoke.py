"""jax.grad through 50 steps of the dam break matches a central finite difference."""
import jax
import jax.numpy as jnp
import numpy as np

from sphjax import case, observe, pairs, rollout, scan_steps
from sphjax.step import make_step, neighbor_search


def test_grad_of_kinetic_energy_wrt_alpha(x64):
    cfg = case.load("cases/dam_break.toml", ["dp=0.1", "precision=\"float64\""])
    scene, particles, params = case.build(cfg)
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    nf = scene.n_fluid
    mass = jnp.asarray(particles.mass[:nf])

    def ek_after(alpha):
        p = params.replace(alpha=alpha)
        (st, nb, _), _ = scan_steps(step, state, p, nbrs, 50, checkpoint=True)
        return observe.kinetic_energy(st.velocity[:nf], mass)

    f = jax.jit(ek_after)
    g = jax.jit(jax.grad(ek_after))(jnp.asarray(0.5))
    eps = 1e-4
    fd = (f(0.5 + eps) - f(0.5 - eps)) / (2 * eps)
    assert np.isfinite(float(g)) and float(g) != 0.0
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-4)


def _count(jaxpr, name):
    """Equations named `name` in a jaxpr and every jaxpr nested in it (scan, cond, remat...),
    but for pairs.shared's conditionals (fusion boundaries, not a rebuild)."""
    n = 0
    for eqn in jaxpr.eqns:
        if pairs.SHARED in str(eqn.source_info.name_stack):
            continue  # neither it nor the jaxprs inside it
        n += eqn.primitive.name == name
        for p in eqn.params.values():
            for sub in (p if isinstance(p, (tuple, list)) else (p,)):
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    n += _count(inner, name)
    return n


def test_backward_pass_does_not_rebuild_the_neighbour_list():
    """A checkpointed step saves its list's indices (rollout.SAVE_NEIGHBORS): the gradient's
    program holds the rebuild's lax.cond of the forward pass only, not a second one in the
    backward pass's recomputation of each step."""
    cfg = case.load("cases/dam_break.toml", ["dp=0.1"])
    scene, particles, params = case.build(cfg)
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)

    def ek_after(alpha, checkpoint=True):
        (st, _, _), _ = scan_steps(step, state, params.replace(alpha=alpha), nbrs, 3,
                                   checkpoint=checkpoint)
        return jnp.sum(st.velocity ** 2)

    forward = _count(jax.make_jaxpr(ek_after)(0.5).jaxpr, "cond")
    grad = _count(jax.make_jaxpr(jax.grad(ek_after))(0.5).jaxpr, "cond")
    assert forward >= 1 and grad == forward, (forward, grad)
