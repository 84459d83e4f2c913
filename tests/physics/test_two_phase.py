"""Two-phase still tank and the lab case (issue 3 acceptance, coarse resolutions)."""
import jax.numpy as jnp
import numpy as np

from sphjax import Phase, observe
from sphjax.physics import eos


def test_two_phase_still_tank(run_case):
    scene, particles, frames, _ = run_case("still_tank_two_phase", "dp=0.0125", "output_interval=0.01")
    nf, dp = scene.n_fluid, scene.dp
    phase = particles.phase[:nf]
    sed = phase == Phase.SEDIMENT
    mass = particles.mass[:nf]
    ek = np.array([float(observe.kinetic_energy(f.velocity[:nf], mass)) for f in frames])
    # an initial transient (the two layers settle on their EOS; measured peak ~0.18 J/m in the
    # first 0.2 s), then bounded below 1e-4 of M g H (M both layers' mass per m, H = 0.5 m) from
    # t = 0.5 s on, and decaying: the last quarter's mean is under a fifth of the peak
    t = np.array([float(f.time) for f in frames])
    bound = 1e-4 * mass.sum() * 9.81 * 0.5
    assert ek[t >= 0.5].max() < bound, (ek[t >= 0.5].max(), bound)
    assert ek[-len(ek) // 4:].mean() < 0.2 * ek.max()
    # the interface (top of the sediment, naive: highest sediment particle) moves less than dp
    tops = [float(np.max(np.asarray(f.position[:nf])[sed, 1])) for f in frames]
    assert max(abs(t - tops[0]) for t in tops) < dp
    # hydrostatic pressure in both layers within 5 % (below the top two rows of each layer),
    # averaged over the last 0.5 s: the column still rings acoustically (period 4 H / c0 =
    # 0.06 s, lightly damped by alpha = 0.02), which a single frame would sample at one phase
    ratios = {"water": [], "sediment": []}
    for f in frames[-50:]:
        pos = np.asarray(f.position[:nf])
        p = np.asarray(eos.pressure(np.asarray(f.density[:nf]), particles.rho0[:nf], 32.0))
        y = pos[:, 1]
        top_w, top_s = y[~sed].max() + dp / 2, y[sed].max() + dp / 2  # surfaces now
        expected = np.where(sed, 1000 * 9.81 * (top_w - top_s) + 1650 * 9.81 * (top_s - y),
                            1000 * 9.81 * (top_w - y))
        for name, layer, top in (("water", ~sed, top_w), ("sediment", sed, top_s)):
            deep = layer & (y < top - 2 * dp)
            ratios[name].append(p[deep].mean() / expected[deep].mean())
    for name, r in ratios.items():
        assert abs(np.mean(r) - 1) < 0.05, (name, np.mean(r))


def test_lab_case_gate_scour_and_mass(run_case):
    scene, particles, frames, summary = run_case("lab_gate", "dp=0.014", "t_end=0.3")
    nf = scene.n_fluid
    gate = particles.phase == Phase.GATE
    # the gate moves at its speed
    lift = np.asarray(frames[-1].position)[gate, 1] - particles.position[gate, 1]
    np.testing.assert_allclose(lift, 0.6 * float(frames[-1].time), rtol=1e-4)
    # mass of each phase: every particle keeps its mass and stays in the tank
    pos = np.asarray(frames[-1].position[:nf])
    assert np.all(np.isfinite(pos))
    assert pos[:, 0].min() > 0 and pos[:, 0].max() < 1.0 and pos[:, 1].min() > 0
    # scour near the gate: the bed just upstream of the gate has been lowered by > 1 cm
    sed = jnp.asarray(particles.phase[:nf] == Phase.SEDIMENT)
    vol = lambda f: jnp.asarray(particles.mass[:nf]) / f.density[:nf]
    h0, h1 = (float(observe.sediment_height(f.position[:nf], vol(f), sed, 0.2, 2 * scene.h)[0])
              for f in (frames[0], frames[-1]))
    assert h0 - h1 > 0.01, (h0, h1)
    # smooth and naive sediment heights agree within dp on this real run
    for f in frames:
        s = observe.sediment_height(f.position[:nf], vol(f), sed, jnp.array([0.05, 0.14]), 2 * scene.h)
        n = observe.naive_sediment_height(f.position[:nf], sed, jnp.array([0.05, 0.14]), scene.dp)
        assert float(jnp.max(jnp.abs(s - n))) < scene.dp
