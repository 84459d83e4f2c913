import jax.numpy as jnp
import numpy as np

from sphjax import kernels


def test_wendland_integrates_to_one():
    h = 0.013
    x = np.linspace(-2.05 * h, 2.05 * h, 801)
    X, Y = np.meshgrid(x, x)
    q = np.hypot(X, Y) / h
    integral = float(jnp.sum(kernels.w(jnp.asarray(q), h))) * (x[1] - x[0]) ** 2
    assert abs(integral - 1.0) < 1e-3


def test_gradient_matches_finite_difference(x64):
    if True:
        h = 0.026
        r = jnp.linspace(0.001, 2.1 * h, 57, dtype=jnp.float64)
        fd = (kernels.w((r + 1e-7) / h, h) - kernels.w((r - 1e-7) / h, h)) / 2e-7
        np.testing.assert_allclose(kernels.dw(r / h, h), fd, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(kernels.f_over_r(r / h, h) * r, kernels.dw(r / h, h), rtol=1e-12)
        assert np.isfinite(float(kernels.f_over_r(0.0, h)))
        assert float(kernels.w(2.0, h)) == 0.0 and float(kernels.dw(2.5, h)) == 0.0
