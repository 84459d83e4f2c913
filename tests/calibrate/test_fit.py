"""Calibration: optimisers on a known problem, one compiled function for every iteration, and a
small twin experiment on the lab case (two parameters, coarse), a blown-up Jacobian refused."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from calibrate import optim
from calibrate.fit import Fit
from calibrate.twin import BOUNDS, CAP, TRUTH, synthetic
from sphjax import case


def test_optimisers_on_a_quadratic_and_rosenbrock_residuals():
    target = jnp.array([1.0, -2.0])
    init, update = optim.adam(lr=0.1)
    adam_step = jax.jit(lambda z, st: update(2 * (z - target), st, z))
    z = jnp.zeros(2)
    st = init(z)
    for _ in range(400):
        z, st = adam_step(z, st)
    np.testing.assert_allclose(z, target, atol=1e-3)
    res = lambda z: jnp.array([10 * (z[1] - z[0] ** 2), 1 - z[0]])
    cost = lambda z: 0.5 * jnp.sum(res(z) ** 2)
    init, update = optim.levenberg_marquardt()
    lm_step = jax.jit(lambda z, st: update(res(z), jax.jacfwd(res)(z), st, z, cost))
    z = jnp.array([-1.2, 1.0])
    st = init(z)
    for _ in range(100):
        z, st, _ = lm_step(z, st)
    np.testing.assert_allclose(z, [1.0, 1.0], atol=1e-6)


def test_lm_stalls_at_a_minimum_and_not_far_from_it():
    """optim.stalled: a rejected trial whose Gauss-Newton model promised < ftol of the cost ends
    the fit (more damping only shrinks the promise); far from the minimum it does not."""
    res = lambda z: jnp.array([10 * (z[1] - z[0] ** 2), 1 - z[0], z[0] - 0.5])
    cost = lambda z: 0.5 * jnp.sum(res(z) ** 2)
    noisy = lambda z: cost(z) + 1e-3      # a trial reads 1.6 % worse, as a rollout's rounding
    init, update = optim.levenberg_marquardt()
    z = jnp.array([0.751, 0.5625])        # next to the minimum (0.75, 0.5625), cost 0.0625
    st = init(z)
    _, st, accepted = update(res(z), jax.jacfwd(res)(z), st, z, noisy)
    assert not bool(accepted) and optim.stalled(st, float(cost(z)), 0.01)
    # far away the rejected trial's model still promised a real share of the cost: not stalled
    z = jnp.array([-1.2, 1.0])
    st = init(z)
    _, st, accepted = update(res(z), jax.jacfwd(res)(z), st, z, lambda z: cost(z) + 1e6)
    assert not bool(accepted) and not optim.stalled(st, float(cost(z)), 0.01)


def test_twin_two_parameters_recovers_truth_without_retrace():
    """The twin experiment, small: both Bingham-Cross parameters from 3x the truth, with the
    default --jacobian auto, which keeps the exact Jacobian on this smooth rollout. (float32 at
    notebooks/calibration.ipynb's settings, so the notebook's run finds these compiled programs
    in the suite's compilation cache, tests/conftest.py.)"""
    cfg = case.load("lab_gate", ["dp=0.025", "t_end=0.12", f"sediment.mu_max={CAP}"])
    obs = synthetic(cfg, truth=TRUTH)
    truth = np.array(list(TRUTH.values()))
    fit = Fit(cfg, obs, list(TRUTH), bounds=BOUNDS)
    traces = []
    res = fit.run(method="lm", iters=15, p_init=3 * truth,
                  log=lambda s: s.startswith("iter") and traces.append(fit.traces))
    np.testing.assert_allclose(res["fitted"], truth, rtol=0.02)
    assert res["history"][-1]["error"] < 0.01 * res["history"][0]["error"]
    # compiled once each, for every iteration: the batched differences, the exact Jacobian and
    # its one-tangent check, the trial-cost run
    assert traces[0] == traces[-1] == 4, traces
    first = res["history"][0]["jacobian"]
    assert first["used"] == "ad" and "agree" in first["reason"], first
    assert all(h["jacobian"]["used"] in ("ad", "broyden") for h in res["history"])
    assert np.all(np.isfinite(res["standard_errors"])) and abs(res["correlation"][0][1]) < 1


def test_a_blown_up_jacobian_stops_the_fit_naming_the_parameter():
    from calibrate.fit import FitError

    fit = Fit.__new__(Fit)           # only the check, no rollout
    fit.names = ["sediment.K", "sediment.n"]
    fit._check_jacobian(np.array([[0.3, -2.0], [1.0, 0.0]]), "ad")        # ordinary: passes
    with pytest.raises(FitError, match=r"up to 1\.8e\+17 for sediment\.n\): the exact derivative"):
        fit._check_jacobian(np.array([[0.3, 1.8e17], [1.0, 0.0]]), "ad")
    with pytest.raises(FitError, match=r"not finite for sediment\.K\): narrow the bounds"):
        fit._check_jacobian(np.array([[np.nan, 1.0], [1.0, 0.0]]), "fd")


class _StubModel:
    """The part of a ForwardModel that an overflow touches, counting what the fit asks."""

    def __init__(self):
        self.capacity, self.grown, self.allocated = 32, 0, []
        self.nbrs0 = type("L", (), {"idx": np.zeros((4, 32))})()

    def grow_sublists(self):
        self.grown += 1

    def allocate(self, multiplier):
        self.allocated.append(multiplier)
        self.capacity = 8 * int(np.ceil(32 * multiplier / 8))


@pytest.mark.parametrize("codes, sublists", [
    ([16, 0], True),                      # only a sub-list ran out: K stays, sub-lists grow
    ([1, 0], False),                      # a full row: K grows
    ([np.array([0, 16, 16]), 0], True),   # a batch (finite differences), sub-lists only
    ([np.array([16, 1, 0]), 0], False),   # a batch where one member's row is full
])
def test_an_overflow_grows_what_ran_out_and_redoes_the_evaluation(codes, sublists):
    fit = Fit.__new__(Fit)
    fit.model, fit.capacity_multiplier, said = _StubModel(), 1.0, []
    fit.log, fit._compile, fit.data = said.append, lambda: None, ("values", "weights")
    left = iter(codes)  # a program takes the data last (Fit._call passes it)
    fit._stub = lambda data: ("result", {"overflow": np.asarray(next(left))})
    assert fit._call("_stub", lambda o: o[1])[0] == "result"
    assert fit.model.grown == (1 if sublists else 0)
    assert fit.model.allocated == ([] if sublists else [1.25])
    assert fit.model.capacity == (32 if sublists else 40)
    assert len(said) == 1 and ("sub-lists ran out" in said[0]) == sublists
