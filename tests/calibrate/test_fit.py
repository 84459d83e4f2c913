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


def test_lm_rejects_a_step_the_bounds_cut_to_nothing():
    """At a bound the gradient pushes through, the projected step is zero: LM must not accept
    it on a cost that reads a rounding lower (before, it moved nowhere and called that a step)."""
    res = lambda z: z - 2.0                  # the minimum lies beyond the bound z <= 1
    cost = lambda z: 0.5 * jnp.sum(res(z) ** 2)
    init, update = optim.levenberg_marquardt(project=lambda z: jnp.minimum(z, 1.0))
    z = jnp.array([1.0])
    st = init(z)
    z_new, st, accepted = update(res(z), jax.jacfwd(res)(z), st, z,
                                 lambda z: cost(z) * (1.0 - 1e-6))   # a rounding's gain
    assert not bool(accepted)
    assert float(z_new[0]) == 1.0 and float(st.damping) > 1e-2   # damped, for a shorter try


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


def _quadratic_fit(z_star, jacobian_sign, batch_bias=0.0):
    """A Fit without a rollout: residuals z - z_star (log-space), their finite-difference
    Jacobian jacobian_sign * I (-1: pointing the wrong way, as a chaotic rollout's differences
    can), the box [-4, 4]^2. batch_bias: a batched run's residuals read that much (relative)
    lower than a single run's, as float32 reduction order can make them."""
    def res(z):
        return jnp.asarray(np.asarray(z, float) - z_star, jnp.float32)

    ok = lambda n=(): dict(unstable=np.zeros(n, bool))  # noqa: E731
    fit = Fit.__new__(Fit)
    fit.names, fit.log, fit.loss_kind = ["a", "b"], lambda s: None, "lsq"
    fit.lo, fit.hi = jnp.full(2, -4.0), jnp.full(2, 4.0)
    fit.obs_v = jnp.zeros(2)
    fit.model = type("M", (), {"capacity": 32})()
    fit._res = lambda z: (res(z), (res(z), ok()))
    fit._res_batch = lambda zs: (jnp.stack([res(z) * (1 - batch_bias) for z in np.asarray(zs)]),
                                 (None, ok(len(zs))))
    fit._jac_fd = lambda z, log=None: (jacobian_sign * jnp.eye(2), fit._res(z))
    return fit


def test_lm_out_of_steps_looks_around_without_derivatives_and_goes_on():
    """Where every LM step along a (wrong-way) Jacobian is rejected, the fit does not stop at
    the start: a pattern search (k + 1 points 22 %, then 11 % away) finds lower points and LM
    goes on from each, until no pattern point is lower: it ends within a pattern step of the
    minimum, and says so. With the right Jacobian no pattern search is needed."""
    z_star = np.array([-0.5, -1.0])
    fit = _quadratic_fit(z_star, -1.0)
    z0 = z_star + np.array([1.0, 1.0])
    res = fit.run(method="lm", iters=200, p_init=np.exp(z0), jacobian="fd", broyden=0)
    moves = [p for p in res["pattern_searches"] if p["moved"]]
    assert len(moves) >= 3 and not res["pattern_searches"][-1]["moved"]
    assert "no point of a pattern search 22/11 % away was lower" in res["stop_reason"]
    assert np.linalg.norm(np.log(res["fitted"]) - z_star) < 0.15      # started 1.41 away
    assert res["error"] < 0.15 * res["history"][0]["error"]
    for p in moves:   # each move was confirmed by a single run below the point it left
        tried = p["tried"][-1]
        assert tried["single_error"] is not None and tried["single_error"] <= min(tried["errors"]) + 1e-6
    pattern_runs = sum(len(t["points"]) + t["single_run"]
                       for p in res["pattern_searches"] for t in p["tried"])
    assert res["forward_evaluations"] >= pattern_runs + len(res["history"])   # counted as runs
    good = _quadratic_fit(z_star, 1.0).run(method="lm", iters=50, p_init=np.exp(z0),
                                           jacobian="fd", broyden=0)
    assert good["pattern_searches"] == [] and good["error"] < 1e-4


def test_a_pattern_search_on_a_bound_does_not_take_its_own_point_for_a_better_one():
    """The minimum beyond the box's edge: the search walks to the bound and stops there. The
    point the box puts back on z is left out of the batch (a batch member's rounding could have
    "moved" LM onto where it was, and the fit cycled to its iteration cap)."""
    z_star = np.array([5.0, -1.0])   # a > 4: outside the box [-4, 4]^2
    fit = _quadratic_fit(z_star, -1.0, batch_bias=1e-6)
    res = fit.run(method="lm", iters=200, p_init=np.exp([3.0, -1.0]), jacobian="fd", broyden=0)
    assert "pattern search" in res["stop_reason"], res["stop_reason"]
    np.testing.assert_allclose(np.log(res["fitted"]), [4.0, -1.0], atol=1e-5)
    last = res["pattern_searches"][-1]["tried"][0]
    on_z = [e for e, p in zip(last["errors"], np.log(last["points"]))
            if np.allclose(p, np.log(res["fitted"]), atol=1e-6)]
    assert on_z and all(np.isnan(e) for e in on_z)
    # z's own point, read lower in the batch, is not run alone again: every other point is higher
    assert not any(t["single_run"] for t in res["pattern_searches"][-1]["tried"])
    moved_to = [tuple(np.round(p["params"], 6)) for p in res["pattern_searches"] if p["moved"]]
    assert len(moved_to) == len(set(moved_to))   # never the same point twice
