"""jax.grad through 50 steps of the dam break matches a central finite difference."""
import jax
import jax.numpy as jnp
import numpy as np

from sphjax import case, observe, rollout, scan_steps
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
