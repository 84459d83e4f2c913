"""A rollout's clock: the time after n steps is n dt to float32 rounding, not a float32 sum of n
dt, which drifts (every addition rounds the same way): Birnbaum's 134,000 steps had ended 0.031 s
late at 25 s."""
import jax
import numpy as np

from sphjax import case, rollout
from sphjax.step import make_step, neighbor_search


def test_the_time_after_many_steps_is_n_dt_not_a_drifting_sum():
    cfg = case.load("still_tank", ["dp=0.1", "t_end=1.0"])
    scene, particles, params = case.build(cfg)
    assert scene.precision == "float32"
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    n = 20_000
    run = jax.jit(lambda s, nb: rollout.scan_steps(step, s, params, nb, n)[0][0].time)
    t = float(run(state, nbrs))
    dt = np.float32(scene.dt)
    exact = n * float(dt)
    summed = np.float32(0.0)
    for _ in range(n):   # what `state.time + dt` in every step gives
        summed = np.float32(summed + dt)
    ulp = float(np.spacing(np.float32(exact)))
    assert abs(float(summed) - exact) > 20 * ulp       # the sum drifts: the test can fail
    assert abs(t - exact) <= 2 * ulp, (t, exact, float(summed))
