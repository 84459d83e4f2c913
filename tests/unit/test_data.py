import numpy as np

from sphjax import data


def test_loaders_units_and_shapes():
    T, Z = data.martin_moyce_front()
    assert len(T) == 15 and Z[0] == 1.11 and np.all(np.diff(T) > 0)
    when, x = data.rondon_loose_front()
    assert len(when) == 10 and 0.06 < x[0] < 0.08 and x.max() < 0.3  # cm -> m
    prof = data.rondon_loose_profiles()
    assert set(prof) == {0.66, 1.32, 2.0, 4.0} and prof[0.66][0].max() < 0.3
    when, x = data.birnbaum_front()
    assert len(when) > 700 and abs(x[0] - 0.2) < 0.03 and x.max() < 0.8  # measured from x = 0


def test_front_error_is_eq26():
    t = np.array([0.0, 1.0, 2.0])
    err = data.front_error(np.array([1.0, 2.0, 9.0]), np.array([1.0, 2.0, 3.0]), t, 1.1 * t)
    assert err["n"] == 2 and abs(err["error"] - 0.1) < 1e-12
