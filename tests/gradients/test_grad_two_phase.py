"""jax.grad of the sediment height at x = 0.05 m, t = 0.2 s (lab case, coarse) with respect to
mu_B, tau_B and the gate speed matches central finite differences."""
import jax
import jax.numpy as jnp
import numpy as np

from sphjax import Phase, case, observe, rollout, scan_steps
from sphjax.neighbors import overflowed
from sphjax.step import make_step, neighbor_search


def test_grad_sediment_height_wrt_rheology_and_gate(x64):
    cfg = case.load("cases/lab_gate.toml", ["dp=0.02", "precision=\"float64\"",
                                            "sediment.mu_max=12.0",
                                            "neighbors.capacity_multiplier=2.0"])
    scene, particles, params = case.build(cfg)
    n_steps = round(0.2 / scene.dt)
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    nf = scene.n_fluid
    sed = jnp.asarray(particles.phase[:nf] == Phase.SEDIMENT)
    mass = jnp.asarray(particles.mass[:nf])
    names = ("mu_B", "tau_B", "gate_speed")

    def height(theta):
        p = params.replace(**dict(zip(names, theta)))
        (st, nb, _), _ = scan_steps(step, state, p, nbrs, n_steps, checkpoint=True)
        h = observe.sediment_height(st.position[:nf], mass / st.density[:nf], sed, 0.05, 2 * scene.h)
        return h[0], nb

    theta0 = jnp.array([params.mu_B, params.tau_B, params.gate_speed])
    (h0, nb), g = jax.jit(jax.value_and_grad(height, has_aux=True))(theta0)
    assert not overflowed(nb)
    f = jax.jit(lambda th: height(th)[0])
    fd = []
    for k in range(3):
        e = jnp.zeros(3).at[k].set(1e-3 * theta0[k])
        fd.append(float((f(theta0 + e) - f(theta0 - e)) / (2 * e[k])))
    g = np.asarray(g)
    print("autodiff", g, "central FD", fd)
    assert np.all(np.isfinite(g)) and np.all(g != 0)
    np.testing.assert_allclose(g, fd, rtol=0.01)  # measured 0.2 %, 0.02 %, 0.3 %
