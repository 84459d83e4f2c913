"""A fit's tangents and batch members spread over two CPU devices (calibrate/spread.py) give the
one-device results, really run on both devices, and come back on one (the next single-device
program is not compiled again). In float64: the spread must be the same arithmetic, and in float32
the rollout's round-off, which each CPU's vector code orders its own way, grows to 1e-3 of the
gradient on one machine and 2e-5 on another (measured), which says nothing of the spread."""
import json
import os
import subprocess
import sys
import textwrap

ROOT = os.path.join(os.path.dirname(__file__), "../..")

SPREAD = textwrap.dedent("""
    import json, jax
    jax.config.update("jax_num_cpu_devices", 2)
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp, numpy as np
    from calibrate import jacobian
    from calibrate.fit import Fit
    from calibrate.twin import BOUNDS, CAP, TRUTH, synthetic
    from sphjax import case
    from sphjax.ensemble import MEMBERS

    cfg = case.load("lab_gate", ["dp=0.03", "t_end=0.06", "precision=float64",
                                 f"sediment.mu_max={CAP}"])
    fit = Fit(cfg, synthetic(cfg, truth=TRUTH), list(TRUTH), bounds=BOUNDS, log=lambda s: None)
    z = np.asarray(fit.to_z(2 * np.array(list(TRUTH.values()))))
    cost = lambda z: fit._cost_aux(z, fit.data, tangent=True)[0]
    basis = jnp.eye(2, dtype=z.dtype)
    g_one = jax.jit(lambda z: jax.vmap(lambda v: jax.jvp(cost, (z,), (v,))[1])(basis))(z)
    J_one = jax.jit(jax.jacfwd(fit._residuals_with_r, has_aux=True))(z, fit.data)[0]
    zs = jacobian.stencil(z)                       # 3 rows: padded to 4, 2 on each device
    one = lambda z: fit._residuals(z, fit.data, step=fit.model.step_batched)
    rb_one = jax.jit(jax.vmap(one, axis_name=MEMBERS))(zs)[0]

    (c, aux), g = fit._vg(z)
    J, _ = fit._jac(z)
    rb, _ = fit._res_batch(zs)
    parts = {k: getattr(fit, k).lower(*a, fit.data).as_text().count("num_partitions = 2")
             for k, a in (("_vg_fn", (z,)), ("_jac_ad_fn", (z,)), ("_res_batch_fn", (zs,)))}
    fit._res(z); fit._res(np.asarray(c)[None] * 0 + z)  # after the spread programs' outputs
    rel = lambda a, b: float(np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b)))
    print(json.dumps(dict(
        devices=jax.local_device_count(), partitions=parts,
        on_one_device=[len(a.sharding.device_set) for a in (g, J, rb)],
        res_compiles=fit._res_fn._cache_size(),
        grad=rel(g, g_one), jac=rel(J, J_one), batch=rel(rb, rb_one),
        grad_scale=float(np.max(np.abs(g_one))))))
""")

def run(code, env):
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_tangents_and_batches_spread_over_two_devices_equal_one_device():
    out = run(SPREAD, dict(os.environ))
    assert out["devices"] == 2
    # each program is one SPMD program over both devices
    assert out["partitions"] == {"_vg_fn": 1, "_jac_ad_fn": 1, "_res_batch_fn": 1}, out
    assert out["on_one_device"] == [1, 1, 1]   # _call brings the results to one device
    assert out["res_compiles"] == 1            # so the forward run is compiled once
    assert out["grad_scale"] > 0
    # float64: one tangent per program against two vmapped, 2 members against 3 (another
    # order of the reductions): measured 3e-13, 4e-15 and 4e-13 of the largest entry (in
    # float32 8.8e-4, 1.7e-3 and 2.6e-4 on this project's CPU of 2026-12-23, 2e-5, 4e-6 and
    # 8e-5 on an earlier one)
    assert out["grad"] < 1e-9 and out["jac"] < 1e-9, out
    assert out["batch"] < 1e-9, out
