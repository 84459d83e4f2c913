"""Still tank (issue 2 acceptance): after 2 s the water is still, hydrostatic, inside the walls."""
import numpy as np

from sphjax import observe
from sphjax.physics import eos

# E_k bound: 1e-4 of the potential energy scale M g H of the 0.5 m x 0.5 m column (0.12 J/m,
# a mean speed ~ 3 cm/s); measured ~0.03 J/m at dp = 0.025.
EK_BOUND = 1e-4 * (1000.0 * 0.5 * 0.5) * 9.81 * 0.5


def test_still_tank_stays_still(run_case):
    scene, particles, frames, _ = run_case("still_tank", "dp=0.025")
    nf = scene.n_fluid
    last = frames[-1]
    mass = particles.mass[:nf]
    ek = [float(observe.kinetic_energy(f.velocity[:nf], mass)) for f in frames]
    # kinetic energy small throughout (the square start lattice rearranges near t ~ 1 s: a
    # transient that peaks at ~0.04 J/m and decays, measured over 8 s)
    assert max(ek) < EK_BOUND, max(ek)
    pos = np.asarray(last.position[:nf])
    # no particle passes a wall (tank faces at x = 0, x = 0.5, y = 0; the boundary particles'
    # inner row is dp/2 beyond them), none flew off
    allpos = np.concatenate([np.asarray(f.position[:nf]) for f in frames])
    assert allpos[:, 0].min() > 0.0 and allpos[:, 0].max() < 0.5 and allpos[:, 1].min() > 0.0
    assert pos[:, 1].max() < 0.5 + scene.dp
    # bottom pressure = rho g (H - y) within 5 %, H = 0.5 m (mean over the bottom row)
    p = np.asarray(eos.pressure(np.asarray(last.density[:nf]), particles.rho0[:nf], 32.0))
    bottom = pos[:, 1] < pos[:, 1].min() + 0.5 * scene.dp
    expected = 1000.0 * 9.81 * (0.5 - pos[bottom, 1])
    assert abs(p[bottom].mean() / expected.mean() - 1.0) < 0.05, (p[bottom].mean(), expected.mean())
    # the free surface has not drifted by more than one spacing
    assert abs(pos[:, 1].max() - (0.5 - 0.5 * scene.dp)) < scene.dp
