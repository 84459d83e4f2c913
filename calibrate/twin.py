"""Twin experiment: synthetic observations from known Params, then fits from wrong starts.

    python -m calibrate.twin [--dp 0.02] [--t-end 0.3] [--noise 0.02] [--method lm]
    python -m calibrate.twin --write OBS.csv [--truth 0.3,30] [--obs-width 1.5] [--noise 0.01]

Synthetic sediment-height curves at x = 0.05 and 0.14 m of the lab case (every 0.02 s) from
(mu_B*, tau_B*); fits start from 3x and 1/3x the truth. Prints JSON lines and a table.
--write saves the observations as a CSV for `sphjax calibrate lab_gate --data OBS.csv` instead,
made as a measurement would differ from the model's observable: the column integral over a
bump --obs-width times the model's width (2h), times (1 + noise N(0, 1)) at a fixed seed.
"""
from __future__ import annotations

import argparse
import json

import jax
import numpy as np

from sphjax import case, compile_cache

from . import observations
from .fit import Fit
from .observations import Observations

# Both terms of the Bingham-Cross law matter at the scour's shear rates (10-100 1/s) for this
# truth: mu_B gdot ~ tau_B at gdot ~ 20 1/s, and the cap mu_max = 100 Pa s only acts near rest.
# (Measured: with mu_B = 0.5, tau_B = 50 and a cap of 10 Pa s the stress is ~tau_B wherever the
# bed flows, mu_B is not identifiable from heights, and fits from 1/3 of the truth stop at
# mu_B = 0.09 with an error of 3e-6: a valley in the landscape, correlation -0.94.)
TRUTH = {"sediment.mu_B": 1.0, "sediment.tau_B": 20.0}
BOUNDS = [[0.1, 10.0], [2.0, 200.0]]
CAP = 100.0  # mu_max, Pa s


def synthetic(cfg, stations=(0.05, 0.14), every=0.02, truth=TRUTH, noise=0.0, seed=0,
              width=1.0):
    t = np.arange(every, cfg["t_end"] + 1e-9, every)
    tt, xx = np.meshgrid(t, stations, indexing="ij")
    obs = Observations(("sediment_height",) * tt.size, tt.ravel(), xx.ravel(),
                       np.ones(tt.size), np.ones(tt.size))
    fit = Fit(cfg, obs, list(truth), bounds=[[v / 100, v * 100] for v in truth.values()])
    fit.model.b *= width   # the observable's bump width, read when the rollout is traced
    pred = np.asarray(fit._res(fit.to_z(list(truth.values())))[1][0])
    if noise:
        pred = pred * (1 + noise * np.random.default_rng(seed).standard_normal(pred.shape))
    return Observations(obs.quantity, obs.t, obs.x, pred, obs.weight)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--method", default="lm")
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--write", default=None, help="save the observations as this CSV, no fit")
    ap.add_argument("--truth", default=None, help="mu_B,tau_B (default: TRUTH)")
    ap.add_argument("--obs-width", type=float, default=1.0)
    a = ap.parse_args()
    compile_cache.enable()
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    over = [f"dp={a.dp}", f"t_end={a.t_end}", f"sediment.mu_max={CAP}"]
    if a.x64:
        over.append('precision="float64"')
    cfg = case.load("lab_gate", over)
    if a.write:
        mu, tau = (float(v) for v in a.truth.split(",")) if a.truth else TRUTH.values()
        obs = synthetic(cfg, truth={"sediment.mu_B": mu, "sediment.tau_B": tau}, noise=a.noise,
                        width=a.obs_width)
        observations.save(obs, a.write, comment=(
            f"twin of lab_gate: {' '.join(over)}, truth mu_B {mu:g}, tau_B {tau:g}, observable "
            f"width x{a.obs_width:g}, noise {a.noise:g} (seed 0)"))
        print(f"{len(obs)} observations -> {a.write}")
        return
    obs = synthetic(cfg, noise=a.noise)
    truth = np.array(list(TRUTH.values()))
    for start in (3.0, 1.0 / 3.0):
        fit = Fit(cfg, obs, list(TRUTH), bounds=BOUNDS)
        res = fit.run(method=a.method, iters=a.iters, p_init=truth * start,
                      log=lambda s: print(s, flush=True))
        rel = np.asarray(res["fitted"]) / truth - 1
        z = (np.asarray(res["fitted"]) - truth) / np.asarray(res["standard_errors"])
        print(json.dumps(dict(start=start, noise=a.noise, fitted=res["fitted"],
                              rel_error=rel.tolist(), standard_errors=res["standard_errors"],
                              z_scores=z.tolist(), iterations=len(res["history"]),
                              wall_s=res["wall_s"], traces=fit.traces,
                              correlation=res["correlation"][0][1])))


if __name__ == "__main__":
    main()
