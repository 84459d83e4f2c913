import jax
import numpy as np

from sphjax.physics import eos


def test_tait_eos():
    rho0, c0 = 1000.0, 30.0
    assert float(eos.pressure(rho0, rho0, c0)) == 0.0
    # B = c0^2 rho0 / 7; 1 % compression gives B (1.01^7 - 1)
    np.testing.assert_allclose(float(eos.pressure(1010.0, rho0, c0)),
                               c0**2 * rho0 / 7 * (1.01**7 - 1), rtol=1e-6)
    # inverse, and c^2 = dp/drho
    p = 12345.0
    np.testing.assert_allclose(float(eos.pressure(eos.density(p, rho0, c0), rho0, c0)), p, rtol=1e-5)
    rho = 1020.0
    dpdrho = jax.grad(lambda r: eos.pressure(r, rho0, c0))(rho)
    np.testing.assert_allclose(float(eos.sound_speed(rho, rho0, c0)) ** 2, float(dpdrho), rtol=1e-5)
