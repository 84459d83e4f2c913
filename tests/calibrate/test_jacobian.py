"""Jacobians for LM: the batched finite differences equal run-by-run ones, `--jacobian auto`
turns to differences when the exact Jacobian points the wrong way and records it per iteration,
the agreement test itself, and the global start on a rough 2-D cost."""
import numpy as np
import pytest

from calibrate import jacobian, optim
from calibrate.fit import Fit
from calibrate.twin import BOUNDS, CAP, TRUTH, synthetic
from sphjax import case

NAMES = list(TRUTH)


@pytest.fixture(scope="module")
def small_fit():
    cfg = case.load("lab_gate", ["dp=0.03", "t_end=0.06", f"sediment.mu_max={CAP}"])
    obs = synthetic(cfg, truth=TRUTH)
    return Fit(cfg, obs, NAMES, bounds=BOUNDS, log=lambda s: None)


@pytest.mark.parametrize("central", [False, True])
def test_batched_finite_differences_equal_sequential_runs(x64, central):
    """In float64, where a batch member and a single run agree to round-off. In float32 they
    differ by reduction order, which this rollout amplifies: 5e-4 of the largest residual since
    the walls' two-phase forms (2026-12-21), 20x that in a forward difference's column."""
    cfg = case.load("lab_gate", ["dp=0.03", "t_end=0.06", f"sediment.mu_max={CAP}",
                                 'precision="float64"'])
    fit = Fit(cfg, synthetic(cfg, truth=TRUTH), NAMES, bounds=BOUNDS, log=lambda s: None)
    z = fit.to_z(2 * np.array(list(TRUTH.values())))
    J, (r, _) = fit._jac_fd(z, central=central)
    pts = jacobian.stencil(np.asarray(z), central=central)
    assert len(pts) == (2 if central else 1) * len(z) + 1
    seq = np.array([np.asarray(fit._res(zz)[0]) for zz in pts])
    r_seq, J_seq = jacobian.from_stencil(seq, central=central)
    assert np.abs(J_seq).max() > 1e-3          # the curves do respond to both parameters
    np.testing.assert_allclose(r, r_seq, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(J, J_seq, rtol=1e-7, atol=1e-9 * np.abs(J_seq).max())


def test_forward_and_central_differences_agree_on_a_smooth_rollout(small_fit):
    """The fit's forward stencil (k + 1 runs) is within its O(step) error of the central one."""
    fit = small_fit
    z = fit.to_z(2 * np.array(list(TRUTH.values())))
    J_f, _ = fit._jac_fd(z)
    J_c, _ = fit._jac_fd(z, central=True)
    rel = np.linalg.norm(np.asarray(J_f) - J_c, axis=0) / np.linalg.norm(J_c, axis=0)
    assert np.all(rel < 0.1), rel


def test_auto_switches_to_differences_when_the_exact_jacobian_has_the_wrong_sign(small_fit,
                                                                              monkeypatch):
    fit = small_fit
    exact = fit._jac
    # a rollout whose exact derivative points the wrong way (as a chaotic one's can): negated
    monkeypatch.setattr(fit, "_jac", lambda z: (lambda J, out: (-J, out))(*exact(z)))
    res = fit.run(iters=2, p_init=2 * np.array(list(TRUTH.values())), jacobian="auto")
    first = res["history"][0]["jacobian"]
    assert first["used"] == "fd" and "gradient sign differs" in first["reason"], first
    assert all(h["jacobian"]["used"] in ("fd", "broyden") for h in res["history"])
    assert res["history"][0]["accepted"]        # the differences' step does lower the cost
    assert res["error"] < res["history"][0]["error"]


def test_agreement_rule():
    r = np.array([1.0, -0.5, 0.2])
    J = np.array([[1.0, 0.1], [0.5, -2.0], [0.0, 1.0]])
    assert jacobian.compare(J * 1.05, J, r, ["a", "b"])["agree"]
    off = J.copy()
    off[:, 1] *= 1.5
    out = jacobian.compare(off, J, r, ["a", "b"])
    assert not out["agree"] and out["reason"].startswith("b: exact and finite-difference")
    assert not jacobian.compare(J * 1e9, J, r, ["a", "b"])["agree"]         # blown up
    assert not jacobian.compare(np.full_like(J, np.nan), J, r, ["a", "b"])["agree"]


def test_global_start_finds_the_basin_of_a_rough_cost():
    """cost = |z - z*|^2 / 2 + ripples with a local minimum every ~0.8 in log-space: LM from a
    corner stops in a ripple; from the grid's best point it reaches z*."""
    z_star = np.array([np.pi / 4, -np.pi / 2])   # sin(4 z*) = 0: the ripples vanish there
    res = lambda z: np.concatenate([z - z_star, 0.6 * np.sin(4 * z)])  # noqa: E731

    fit = Fit.__new__(Fit)
    fit.names, fit.log = ["a", "b"], lambda s: None
    fit.lo, fit.hi = np.full(2, -4.0), np.full(2, 4.0)
    fit._res_batch = lambda zs: (np.array([res(z) for z in np.asarray(zs)]),
                                 (None, dict(unstable=np.zeros(len(zs), bool))))
    start = fit.global_start(n=8)

    def lm(z):
        import jax
        import jax.numpy as jnp
        f = lambda z: jnp.concatenate([z - z_star, 0.6 * jnp.sin(4 * z)])  # noqa: E731
        init, update = optim.levenberg_marquardt(max_step=0.5)
        z = jnp.asarray(z, float)
        st = init(z)
        for _ in range(60):
            z, st, _ = update(f(z), jax.jacfwd(f)(z), st, z, lambda z: 0.5 * jnp.sum(f(z) ** 2))
        return np.asarray(z)

    corner = lm([3.0, 3.0])
    assert np.linalg.norm(corner - z_star) > 0.5          # stuck in a ripple away from z*
    found = lm(np.log(start["best"]))
    np.testing.assert_allclose(found, z_star, atol=1e-3)


def test_adams_forward_mode_gradient_is_the_residuals_jacobian_times_residuals(small_fit):
    """Adam's value_and_grad by forward mode (two parameters <= FORWARD_GRAD_MAX): the cost
    0.5 |r|^2 and its gradient J^T r, J the exact residual Jacobian LM uses (jax.jacfwd of the
    residuals, compiled by the tests above), to float32 round-off. (Against reverse mode, the
    jax.value_and_grad through the checkpointed rollout, it agrees to 3e-4: measured, and in
    benchmarks/grad_cost.py.)"""
    from calibrate.fit import FORWARD_GRAD_MAX

    fit = small_fit
    assert len(fit.fields) <= FORWARD_GRAD_MAX and fit.gradient_mode.startswith("forward")
    z = fit.to_z(2 * np.array(list(TRUTH.values())))
    (cost, (pred, aux)), grad = fit._vg(z)
    J, (r, (pred_j, _)) = fit._jac(z)
    r, J = np.asarray(r, float), np.asarray(J, float)
    assert not bool(aux["unstable"]) and np.all(np.abs(J.T @ r) > 0)
    np.testing.assert_allclose(float(cost), 0.5 * r @ r, rtol=1e-4)  # float32, summed apart
    np.testing.assert_allclose(np.asarray(pred), np.asarray(pred_j), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(grad), J.T @ r, rtol=2e-3)


def test_differentiated_programs_run_on_the_wall_sub_lists_with_the_same_residuals(small_fit):
    """The fit's forward runs on the case's list (this coarse lab case: no wall sub-lists, most
    rows touch a wall), its forward-mode programs on the same list with the sub-lists (their
    wall terms' tangents over every slot cost more): the same K and slots, and the residuals of
    both to float32 round-off (the wall terms summed in another order). Their sub-lists have no
    headroom beyond the 64 rows every sub-list gets (a tangent's cost follows the rows): the
    rows with a boundary neighbour + 64, fewer than a forward run's, and not outgrown."""
    import dataclasses

    fit = small_fit
    plain, ad = fit.model.nbrs0, fit.model.nbrs0_ad
    assert plain.wall_idx is None and ad.wall_idx is not None
    nf, idx = fit.scene.n_fluid, np.asarray(plain.idx)
    need = int(np.sum(np.any((idx[:nf] >= nf) & (idx[:nf] < len(idx)), axis=1)))
    roomy = dataclasses.replace(fit.model.search_ad, sublist_headroom=1.5).with_sublists(plain, 0)
    assert ad.wall_idx.shape[0] == min(nf, 64 * -(-(need + 64) // 64))  # need + 64, in 64s
    assert ad.wall_idx.shape[0] <= roomy.wall_idx.shape[0]  # (here both are capped at nf)
    assert fit.model.search_ad.sublist_headroom == 1.0
    np.testing.assert_array_equal(np.asarray(plain.idx), np.asarray(ad.idx))
    assert plain.cell_list_capacity == ad.cell_list_capacity
    z = fit.to_z(2 * np.array(list(TRUTH.values())))
    r_plain, _ = fit._res(z)
    r_ad, jv, _ = fit._jvp(z, np.ones(len(z)))
    assert fit.model.nbrs0_ad.wall_idx.shape == ad.wall_idx.shape  # not redone with them grown
    assert np.abs(np.asarray(r_plain)).max() > 1e-3 and np.all(np.isfinite(np.asarray(jv)))
    np.testing.assert_allclose(np.asarray(r_ad), np.asarray(r_plain), rtol=1e-4, atol=1e-6)


def test_other_data_at_the_same_times_is_the_same_program(small_fit):
    """The observed values and weights are arguments of the fit's programs, not constants: a fit
    to other values at the same times lowers to the same programs (what JAX's persistent cache
    keys on, sphjax.compile_cache), and its residuals are those of its own data."""
    from calibrate.observations import Observations

    fit = small_fit
    o = fit.obs
    other = Fit(fit.cfg, Observations(o.quantity, o.t, o.x, 1.1 * o.value, o.weight), NAMES,
                bounds=BOUNDS, log=lambda s: None)
    z = fit.to_z(2 * np.array(list(TRUTH.values())))
    for k, args in (("_res_fn", (z,)), ("_vg_fn", (z,)), ("_jac_ad_fn", (z,))):
        text = [getattr(f, k).lower(*args, f.data).as_text() for f in (fit, other)]
        assert text[0] == text[1], k
    r, (pred, _) = fit._res(z)
    r_other, (pred_other, _) = other._res(z)
    np.testing.assert_array_equal(pred_other, pred)          # the same model run
    expected = (pred - 1.1 * o.value) / np.abs(1.1 * o.value)  # eq. 26 against the new values
    np.testing.assert_allclose(r_other, o.weight * expected, rtol=1e-5, atol=1e-7)
    assert np.max(np.abs(np.asarray(r_other) - np.asarray(r))) > 1e-3
