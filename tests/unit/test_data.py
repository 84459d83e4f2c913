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


def test_martin_moyce_series_are_the_n2_fronts_in_their_own_units():
    series = data.martin_moyce_front_series()
    T2, Z2 = data.martin_moyce_front()
    T, Z, a = series["Table 2, a = 2.25 in (Ocellaris copy)"]
    assert np.array_equal(T, T2) and np.array_equal(Z, Z2) and a == 0.05715
    for label, (T, Z, a) in series.items():
        assert np.all(np.diff(T) > 0) and np.all(np.diff(Z) > 0), label   # a front only advances
        assert Z[0] >= 1.0 and T[0] >= 0.0 and a in (0.05715, 0.028575), label


def test_martin_moyce_front_error_is_against_the_fixed_start_lag():
    """A simulated front that leads Table 2 by exactly dT scores 0 at dT = 0.25 and a raw error
    well above; one that leads by 0.4 is not excused: the lag is fixed, not re-fitted per run."""
    T, Z = data.martin_moyce_front()
    tau, H = data.martin_moyce_height()
    a, g = 1.0, 9.81
    t = np.linspace(0.0, 1.2, 4801)
    height = 2 * a * np.interp(t * np.sqrt(g / a), np.r_[0.0, tau], np.r_[1.0, H])

    def errors(lead):
        front = a * np.interp(t * np.sqrt(2 * g / a) + lead, np.r_[0.0, T], np.r_[1.0, Z])
        return data.martin_moyce_errors(t, front, height, a=a, g=g)

    err = errors(data.MM_START_LAG_T)
    assert data.MM_START_LAG_T == err["start_lag_T"] == 0.25 and err["n_front"] == 15
    assert err["front"] < 1e-3 and err["height"] < 1e-3 and err["front_raw"] > 0.05, err
    err = errors(0.4)
    assert err["front"] > 0.02 and err["front_shifted"] < 1e-3, err
    assert abs(err["front_best_shift_T"] - 0.4) < 0.01, err
