"""The two time schemes on oscillators: velocity Verlet keeps an undamped oscillation bounded up
to omega dt = 2 (the predictor-corrector's explicit midpoint grows it), and both are second
order, also with a velocity-dependent force and a correction to dx/dt (XSPH's place)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import integrate


def _oscillator(omega, damping=0.0, drift=0.0):
    """y = (x, v, r): x'' = -omega^2 x - damping x', dx/dt = v + drift v (a correction of the
    velocity, as XSPH adds), r' = x (a carried scalar, as density is)."""
    def rates(y, t):
        x, v, r = y
        return (v * (1.0 + drift), -omega**2 * x - damping * v, x), None
    return rates


def _run(scheme, rates, dt, n):
    y = (jnp.array(1.0), jnp.array(0.0), jnp.array(0.0))  # float64: the x64 fixture

    def body(carry, _):
        y, k = carry
        if scheme == "verlet":
            y, k, _ = integrate.velocity_verlet(rates, y, k, 0.0, dt)
        else:
            y, _ = integrate.predictor_corrector(rates, y, 0.0, dt)
        return (y, k), y

    (y, _), ys = jax.lax.scan(body, (y, rates(y, 0.0)[0]), None, length=n)
    return jax.tree.map(np.asarray, y), jax.tree.map(np.asarray, ys)


@pytest.mark.parametrize("omega_dt", [0.5, 1.0, 1.9])
def test_velocity_verlet_keeps_an_undamped_oscillation_bounded(omega_dt, x64):
    _, (x, v, _) = _run("verlet", _oscillator(1.0), omega_dt, 4000)
    energy = 0.5 * (x**2 + v**2)
    # bounded: the last thousand steps reach no higher than the first thousand
    assert energy[-1000:].max() <= 1.001 * energy[:1000].max()
    assert energy.max() < 0.5 / (1 - omega_dt**2 / 4)  # the scheme's own invariant bounds it


def test_the_predictor_corrector_grows_it_where_verlet_does_not(x64):
    omega_dt = 0.5
    _, (x, v, _) = _run("predictor_corrector", _oscillator(1.0), omega_dt, 2000)
    growth = (x[-1]**2 + v[-1]**2) ** 0.5
    np.testing.assert_allclose(np.log(growth) / 2000, np.log1p(omega_dt**4 / 4) / 2, rtol=1e-3)


@pytest.mark.parametrize("scheme", ["verlet", "predictor_corrector"])
def test_both_schemes_are_second_order_with_damping_and_a_drift_correction(scheme, x64):
    omega, damping, drift, t_end = 2.0, 0.3, 0.05, 5.0
    rates = _oscillator(omega, damping, drift)
    errs = []
    for n in (400, 800, 1600, 3200):
        (x, v, r), _ = _run(scheme, rates, t_end / n, n)
        errs.append((x, v, r))
    (x_ref, v_ref, r_ref), _ = _run(scheme, rates, t_end / 25600, 25600)
    e = [abs(x - x_ref) + abs(v - v_ref) + abs(r - r_ref) for x, v, r in errs]
    orders = np.log2(np.array(e[:-1]) / np.array(e[1:]))
    np.testing.assert_array_less(1.9, orders)
