"""Where one tangent's time goes: the fit's one-tangent program with the tangent of one pass left out.

    taskset -c 0 python benchmarks/tangent_split.py [--dp 0.02] [--t-end 0.1] [--repeats 5]

Lab case, the fit's loss (as benchmarks/grad_cost.py) with respect to (mu_B, tau_B), one tangent
(jax.jvp along (1, 1)): what each device runs when `sphjax calibrate` spreads the tangents, one
per core (calibrate/spread.py), hence `taskset -c 0` and one CPU device. Programs, each timed
against the forward rollout in alternated rounds (medians of the per-round ratios):
  - tangent: the whole tangent program (primal and tangent);
  - no fluid-pass tangent: the fluid pairs' sums (pairs.reduce_slots of make_rates' one pass over
    every row's slots: pressure, artificial and laminar viscosity, continuity, density diffusion,
    XSPH) under jax.lax.stop_gradient;
  - no wall-pass tangent: the same for the wall rows' pass (repulsion, the walls' pressure,
    friction and continuity);
  - no rheology tangent: the velocity gradient of the sediment's viscosity (rheology.
    velocity_gradient) under stop_gradient (mu's tangent then only its direct one in mu_B, tau_B).
The difference from the whole is that part's own tangent; what none removes is shared (the
pair geometry, the rheology's viscosity, the walls' Adami pressure, the integrator) plus the
primal. A diagnostic, not a gradient: the left-out tangents are wrong.
Prints JSON and a Markdown table; checks only that each timed program is the one it names (its
derivative is the one printed).
"""
import argparse
import json
import os

os.environ.setdefault("JAX_NUM_CPU_DEVICES", "1")  # noqa: E402 (before jax is imported)

import jax
import jax.numpy as jnp
import numpy as np
from _common import alternated

from sphjax import pairs
from sphjax.physics import rheology

PASSES = {"fluid": 3, "wall": 2}  # make_rates' reduce_slots calls, told apart by their arity


def without_tangent_of(which, plain_reduce, plain_gradient):
    """(pairs.reduce_slots, rheology.velocity_gradient) with one pass's results cut from the
    tangent (which: "fluid", "wall", "rheology" or None)."""
    def reduce_slots(*exprs):
        out = plain_reduce(*exprs)
        return jax.lax.stop_gradient(out) if len(exprs) == PASSES.get(which) else out

    def velocity_gradient(*args, **kw):
        out = plain_gradient(*args, **kw)
        return jax.lax.stop_gradient(out) if which == "rheology" else out
    return reduce_slots, velocity_gradient


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.1)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    from calibrate.fit import Fit
    from calibrate.twin import synthetic
    from sphjax import case

    cfg = case.load("lab_gate", [f"dp={a.dp}", f"t_end={a.t_end}"])
    fit = Fit(cfg, synthetic(cfg), ["sediment.mu_B", "sediment.tau_B"],
              bounds=[[0.05, 5.0], [5.0, 500.0]], log=lambda *_: None)
    z = np.asarray(fit.to_z([0.3, 60.0]))
    plain = pairs.reduce_slots, rheology.velocity_gradient
    tangents = {}  # the loss's derivative along (1, 1) by each: the passes left out differ

    def one_tangent(z):
        return jax.jvp(lambda z: fit._cost_aux(z, fit.data, tangent=True)[0], (z,),
                       (jnp.ones_like(z),))

    # Each program compiled ahead of time (jit(...).lower(z).compile()): a compiled object is
    # never traced again. A jitted function would be traced and compiled anew once
    # jax.clear_caches() had dropped its executable, with whatever patch was then in force (the
    # twenty-fifth session's figures of this script timed the cut programs so).
    calls = {"forward": jax.jit(lambda z: fit._cost_aux(z, fit.data)[0]).lower(z).compile()}
    for name, which in (("tangent", None), ("no fluid-pass tangent", "fluid"),
                        ("no wall-pass tangent", "wall"), ("no rheology tangent", "rheology")):
        pairs.reduce_slots, rheology.velocity_gradient = without_tangent_of(which, *plain)
        jax.clear_caches()  # the rollout's inner jitted functions are traced anew, patched
        try:
            f = jax.jit(lambda z: one_tangent(z)).lower(z).compile()
        finally:
            pairs.reduce_slots, rheology.velocity_gradient = plain
        tangents[name] = float(jax.block_until_ready(f(z))[1])
        calls[name] = f
    runs = alternated({k: (lambda f=f: f(z)) for k, f in calls.items()}, a.repeats)
    after = {k: float(calls[k](z)[1]) for k in tangents}  # the timed programs' own derivatives
    assert after == tangents, (after, tangents)
    ratio = {k: float(np.median(np.array(v) / np.array(runs["forward"])))
             for k, v in runs.items() if k != "forward"}
    out = dict(n_fluid=fit.scene.n_fluid, devices=f"{jax.local_device_count()} cpu",
               seconds={k: float(np.median(v)) for k, v in runs.items()},
               ratio_to_forward=ratio, derivative=tangents,
               fluid_pass_tangent=ratio["tangent"] - ratio["no fluid-pass tangent"],
               wall_pass_tangent=ratio["tangent"] - ratio["no wall-pass tangent"],
               rheology_tangent=ratio["tangent"] - ratio["no rheology tangent"])
    print(json.dumps(out))
    print("\n| program | seconds | forward runs |")
    print("|---|---|---|")
    for k, v in runs.items():
        print(f"| {k} | {np.median(v):.3f} | {ratio.get(k, 1.0):.2f} |")
    print(f"\nleft out, each saves (forward runs): the fluid pass's tangent "
          f"{out['fluid_pass_tangent']:.2f}, the wall pass's {out['wall_pass_tangent']:.2f}, the "
          f"rheology's {out['rheology_tangent']:.2f}")


if __name__ == "__main__":
    main()
