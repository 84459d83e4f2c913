"""Analytic check of the yield-stress physics: a Bingham slump stops with the lubrication-limit
deposit h(x)^2 = 2 tau_y (x_f - x) / (rho g) (cases/bingham_slump.toml).

Tolerances (measured at dp = 3 mm, t = 2 s, when the slump creeps at < 1 cm/s): runout x_f within
10 % (measured 6 % short, still creeping), h(x) within 15 % on 0.25 x_f <= x <= 0.8 x_f (measured
<= 12 %). Near the back wall the deposit keeps an unyielded cap the shallow theory ignores.
"""
import jax.numpy as jnp
import numpy as np

from sphjax import Phase, observe


def test_bingham_slump_deposit_matches_lubrication_limit(run_case):
    scene, particles, frames, _ = run_case("bingham_slump")
    nf, dp = scene.n_fluid, scene.dp
    tau, rho, g = 20.0, 1000.0, 9.81
    c2 = 2 * tau / (rho * g)
    area = 0.06 * 0.06
    x_f = (3 * area / (2 * np.sqrt(c2))) ** (2 / 3)
    last = frames[-1]
    pos = np.asarray(last.position[:nf])
    front = pos[:, 0].max() + 0.5 * dp
    assert abs(front / x_f - 1) < 0.10, (front, x_f)
    xs = np.linspace(0.25, 0.8, 6) * x_f
    sed = jnp.asarray(particles.phase[:nf] == Phase.SEDIMENT)
    vol = jnp.asarray(particles.mass[:nf]) / last.density[:nf]
    h = np.asarray(observe.sediment_height(last.position[:nf], vol, sed, xs, 2 * scene.h))
    exact = np.sqrt(c2 * (x_f - xs))
    np.testing.assert_array_less(np.abs(h / exact - 1), 0.15)
    # it has (nearly) stopped: the fastest particle creeps at under 1 cm/s
    assert np.linalg.norm(np.asarray(last.velocity[:nf]), axis=1).max() < 0.01
