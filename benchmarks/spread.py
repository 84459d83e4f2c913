"""A fit's evaluations spread over the devices (calibrate/spread.py) against the same on one
device, in one process, the calls alternated (medians of the per-round ratios).

    python benchmarks/spread.py [--case lab|birnbaum|ensemble] [--rounds 5] [--cpu-devices N]

lab: lab_gate at dp 0.02 to t = 0.2 s, (mu_B, tau_B), synthetic sediment heights (as
grad_cost.py); birnbaum: the Birnbaum case at dp 0.0084 to t = 0.5 s, the HBP law's (K, n,
tau_B), its dataset. Times one forward run, the forward-mode gradient (one tangent per
parameter: Adam's, and LM's exact Jacobian is the same program) and the finite-difference
stencil's batch (k + 1 runs), each spread and on one device; ensemble: `simulate_ensemble` of 8
lab-case gate speeds (0.3-1.5 m/s) at dp 0.02 to t = 0.3 s over every device against a mesh of
one (its loop time, compile excluded). Prints JSON and a Markdown table;
asserts nothing. Default devices: one CPU device per core, as `sphjax calibrate` makes them.
"""
import argparse
import json

import jax
import numpy as np
from _common import alternated, gradient_on_one_device

SETUPS = dict(
    lab=dict(case="lab_gate", sets=["dp=0.02", "t_end=0.2"],
             names=["sediment.mu_B", "sediment.tau_B"], at=[0.3, 60.0]),
    birnbaum=dict(case="birnbaum", sets=["dp=0.0084", "t_end=0.5"],
                  names=["sediment.K", "sediment.n", "sediment.tau_B"], at=None))


def ensemble_over_devices(rounds):
    from sphjax import ensemble

    cfgs, _, _ = ensemble.members("lab_gate", ["dp=0.02", "t_end=0.3"], [ensemble.parse_vary(
        "gate.speed=0.3,0.45,0.6,0.75,0.9,1.05,1.2,1.5")])
    scene, particles, params = ensemble.batch(cfgs)
    meshes = dict(spread=ensemble.ensemble_mesh(),
                  one_device=jax.sharding.Mesh(np.array(jax.devices()[:1]), (ensemble.AXIS,)))
    loop = {k: [] for k in meshes}
    for _ in range(rounds):
        for k, mesh in meshes.items():
            loop[k].append(ensemble.simulate_ensemble(scene, particles, params, progress=False,
                                                      mesh=mesh)["wall_s"])
    ratio = float(np.median(np.array(loop["spread"]) / loop["one_device"]))
    print(json.dumps(dict(case="ensemble", members=len(cfgs), n_fluid=scene.n_fluid,
                          devices=f"{jax.local_device_count()} {jax.default_backend()}",
                          loop_s=loop, spread_over_one_device=ratio)))
    print(f"\n| ensemble, 8 members ({scene.n_fluid} particles), {jax.local_device_count()} "
          f"device(s) | loop (s) | spread / one device |\n|---|---|---|")
    for k, v in loop.items():
        print(f"| {k} | {np.median(v):.2f} | {ratio if k == 'spread' else 1.0:.3f} |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", choices=sorted(SETUPS) + ["ensemble"], default="lab")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--cpu-devices", type=int, default=None)
    a = ap.parse_args()
    from sphjax.distributed import cpu_devices
    cpu_devices(a.cpu_devices)
    if a.case == "ensemble":
        return ensemble_over_devices(a.rounds)
    from calibrate import jacobian, observations
    from calibrate.fit import Fit
    from calibrate.twin import synthetic
    from sphjax import case
    from sphjax.ensemble import MEMBERS

    s = SETUPS[a.case]
    cfg = case.load(s["case"], s["sets"])
    obs = (synthetic(cfg) if a.case == "lab"
           else observations.from_dataset(s["case"], t_end=cfg["t_end"]))
    fit = Fit(cfg, obs, s["names"], log=lambda m: None)
    z = np.asarray(fit.to_z(s["at"] if s["at"] else [cfg[n] for n in s["names"]]))
    zs = jacobian.stencil(z)
    one = lambda z: fit._residuals(z, fit.data, step=fit.model.step_batched)  # noqa: E731
    fns = dict(
        forward=(jax.jit(lambda z: fit._cost_aux(z, fit.data)[0]), z),
        gradient_spread=(lambda z: fit._vg_fn(z, fit.data), z),
        gradient_one_device=(gradient_on_one_device(fit), z),
        batch_spread=(lambda zs: fit._res_batch_fn(zs, fit.data), zs),
        batch_one_device=(jax.jit(jax.vmap(one, axis_name=MEMBERS)), zs))
    calls = {k: (lambda f=f, x=x: f(x)) for k, (f, x) in fns.items()}
    alternated(calls, 1)  # compiles
    runs = alternated(calls, a.rounds)
    fwd = np.array(runs["forward"])
    ratio = {k: float(np.median(np.array(v) / fwd)) for k, v in runs.items()}
    out = dict(case=a.case, n_fluid=fit.scene.n_fluid, params=s["names"],
               devices=f"{jax.local_device_count()} {jax.default_backend()}",
               batch_members=len(zs), seconds={k: float(np.median(v)) for k, v in runs.items()},
               ratio_to_forward=ratio,
               spread_over_one_device=dict(
                   gradient=float(np.median(np.array(runs["gradient_spread"])
                                            / runs["gradient_one_device"])),
                   batch=float(np.median(np.array(runs["batch_spread"])
                                         / runs["batch_one_device"]))))
    print(json.dumps(out))
    print(f"\n| {a.case} ({out['n_fluid']} particles, {len(z)} parameters), {out['devices']} "
          f"device(s) | seconds | forward runs | spread / one device |")
    print("|---|---|---|---|")
    for k in fns:
        sp = out["spread_over_one_device"].get(k.split("_")[0]) if k.endswith("spread") else None
        print(f"| {k} | {out['seconds'][k]:.2f} | {ratio[k]:.2f} | "
              f"{'' if sp is None else f'{sp:.3f}'} |")


if __name__ == "__main__":
    main()
