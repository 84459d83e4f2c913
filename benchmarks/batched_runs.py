"""Cost of a batch of runs in one vmapped program against one run (the lab case).

    python benchmarks/batched_runs.py [--dp 0.02] [--t-end 0.3] [--rounds 5]

A fit's finite-difference batch (3 members: the LM stencil in (mu_B, tau_B)) and a batch of 8
(a global-start batch), `Fit._res_batch_fn`, and an ensemble chunk of 4 gate speeds (one
compiled chunk of `simulate_ensemble`: `jax.vmap(..., axis_name=MEMBERS)` of `rollout.scan_steps`),
each against one run of the same program's length, the calls alternated (medians of the
per-round ratios). Prints JSON and a Markdown table; asserts nothing.
"""
import argparse
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
from _common import alternated

from calibrate import jacobian
from calibrate.fit import Fit
from calibrate.twin import synthetic
from sphjax import case, ensemble, rollout
from sphjax.step import make_step, neighbor_search


def ensemble_chunk(dp, t_end, members):
    cfgs, _, _ = ensemble.members("lab_gate", [f"dp={dp}", f"t_end={t_end}"],
                                  [("gate.speed", list(np.linspace(0.3, 1.2, members)))])
    scene, particles, params = ensemble.batch(cfgs)
    state0 = rollout.initial_state(scene, particles).replace(active=None)
    nb0 = neighbor_search(scene).allocate(state0.position)
    stack = lambda t: jax.tree.map(lambda x: jnp.stack([x] * members), t)  # noqa: E731
    step = make_step(scene, particles, axis_name=ensemble.MEMBERS)
    prime = jax.jit(jax.vmap(functools.partial(step.prime, fresh=True), axis_name=ensemble.MEMBERS))
    nbrs = stack(nb0)
    states = prime(stack(state0), params, nbrs)

    @jax.jit
    def chunk(states, ps, nbrs):
        one = lambda s, p, nb: rollout.scan_steps(step, s, p, nb, scene.steps_per_frame)[0]  # noqa: E731
        return jax.vmap(one, axis_name=ensemble.MEMBERS)(states, ps, nbrs)

    single = make_step(scene, particles)
    p0 = jax.tree.map(lambda a: a[0], params)
    s0 = single.prime(state0, p0, nb0, fresh=True)
    one_run = jax.jit(lambda s, p, nb: rollout.scan_steps(single, s, p, nb, scene.steps_per_frame)[0])
    return (lambda: chunk(states, params, nbrs)), (lambda: one_run(s0, p0, nb0))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    cfg = case.load("lab_gate", [f"dp={a.dp}", f"t_end={a.t_end}", "sediment.mu_max=100"])
    fit = Fit(cfg, synthetic(cfg), ["sediment.mu_B", "sediment.tau_B"], log=lambda s: None)
    z = fit.to_z([0.9, 90.0])
    zs3 = jnp.asarray(jacobian.stencil(np.asarray(z)), z.dtype)
    zs8 = z + 0.1 * jnp.asarray(np.random.default_rng(0).normal(size=(8, 2)), z.dtype)
    ens, ens_one = ensemble_chunk(a.dp, a.t_end, 4)
    calls = {"one run": lambda: fit._res_fn(z, fit.data),
             "fit batch, 3": lambda: fit._res_batch_fn(zs3, fit.data),
             "fit batch, 8": lambda: fit._res_batch_fn(zs8, fit.data), "one chunk": ens_one,
             "ensemble chunk, 4": ens}
    alternated(calls, 1)  # compiles
    runs = alternated(calls, a.rounds)
    ratio = lambda k, ref: float(np.median(np.array(runs[k]) / np.array(runs[ref])))  # noqa: E731
    rows = [("fit batch, 3", 3, "one run"), ("fit batch, 8", 8, "one run"),
            ("ensemble chunk, 4", 4, "one chunk")]
    out = dict(n_fluid=fit.scene.n_fluid, dp=a.dp, t_end=a.t_end, rounds=runs,
               ratios={k: ratio(k, ref) for k, _, ref in rows})
    print(json.dumps(out))
    print("\n| batch | members | x one run | per member |\n|---|---|---|---|")
    for k, b, ref in rows:
        print(f"| {k} | {b} | {ratio(k, ref):.2f} | {ratio(k, ref) / b:.2f} |")


if __name__ == "__main__":
    main()
