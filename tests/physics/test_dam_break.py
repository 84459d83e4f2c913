"""Dam break vs Martin & Moyce (1952), n^2 = 2, at the coarse test resolution dp = a/25.

Bounds (eq. 26, relative RMS over the Table 2 / Table 6 points up to T = 3.5): the front against
Table 2 shifted by the experiment's fixed start lag dT = 0.25 (data.MM_START_LAG_T, the same for
every run, not re-fitted) <= 3 %, the residual height against Table 6 <= 2 % (README
"Validation"). The raw front error (~12 %, the lag itself) is printed, not bounded.
"""
import numpy as np
import pytest

from sphjax import data, observe


@pytest.mark.parametrize("integrator", ["predictor_corrector", "verlet"])
def test_dam_break_against_martin_moyce(run_case, integrator):
    """The paper's scheme and the one-evaluation velocity Verlet meet the same bounds."""
    scene, particles, frames, summary = run_case("dam_break", "dp=0.04",
                                                 f'integrator="{integrator}"')
    nf, dp = scene.n_fluid, scene.dp
    t = np.array([float(f.time) for f in frames])
    x = np.array([float(observe.front(f.position[:nf], dp)) for f in frames])
    h = np.array([float(observe.column_height(f.position[:nf], dp)) for f in frames])
    assert abs(x[0] - 1.0) < 1e-6 and abs(h[0] - 2.0) < 1e-6  # a = 1 m, 2a = 2 m
    err = data.martin_moyce_errors(t, x, h, a=1.0, g=9.81)
    assert err["n_front"] == 15 and err["n_height"] >= 9
    print(f"front {100 * err['front']:.2f} % at dT = {err['start_lag_T']} "
          f"(raw {100 * err['front_raw']:.2f} %, best delay {err['front_best_shift_T']:.3f}: "
          f"{100 * err['front_shifted']:.2f} %), residual height {100 * err['height']:.2f} %")
    assert err["start_lag_T"] == 0.25
    assert err["front"] <= 0.03, err
    assert err["height"] <= 0.02, err
    # the front never outruns the shallow-water (Ritter) bound x = a + 2 sqrt(g 2a) t
    assert np.all(x <= 1.0 + 2.0 * np.sqrt(9.81 * 2.0) * t + dp)
    # mass is carried by particles: nobody lost through the floor or the back wall
    pos = np.asarray(frames[-1].position[:nf])
    assert pos[:, 1].min() > 0.0 and pos[:, 0].min() > 0.0
