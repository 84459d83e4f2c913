"""Cost of one value_and_grad of a calibration loss relative to one forward rollout, and memory.

    python benchmarks/grad_cost.py [--dp 0.02] [--t-end 0.2] [--x64]

Lab case, loss = eq. 26 on sediment heights at x = 0.05, 0.14 m every 0.02 s, gradient with
respect to (mu_B, tau_B): by reverse mode through the checkpointed rollout (jax.value_and_grad)
and by forward mode (two tangents, what `Fit` uses for Adam with up to three parameters:
calibrate/evaluate.py FORWARD_GRAD_MAX). Memory: XLA's own accounting of the compiled programs
(temporary buffers), per step. The calls alternate over the repeats (medians). Prints JSON and a
Markdown row; asserts nothing.
"""
import argparse
import json
import time

import jax
import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.2)
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    from calibrate.fit import Fit
    from calibrate.twin import synthetic
    from sphjax import case

    over = [f"dp={a.dp}", f"t_end={a.t_end}"] + (['precision="float64"'] if a.x64 else [])
    cfg = case.load("lab_gate", over)
    obs = synthetic(cfg)
    fit = Fit(cfg, obs, ["sediment.mu_B", "sediment.tau_B"], bounds=[[0.05, 5.0], [5.0, 500.0]])
    z = fit.to_z([0.3, 60.0])
    fns = dict(forward=jax.jit(lambda z: fit._cost_aux(z)[0]),
               reverse=jax.jit(jax.value_and_grad(fit._cost_aux, has_aux=True)),
               forward_mode=jax.jit(fit._value_and_grad_forward))
    def once(f):
        t0 = time.perf_counter()
        jax.block_until_ready(f(z))
        return time.perf_counter() - t0

    compile_s = {k: once(f) for k, f in fns.items()}   # the first call compiles
    runs = {k: [] for k in fns}
    for _ in range(a.repeats):   # alternated, so that a slow spell of the machine hits all
        for k, f in fns.items():
            runs[k].append(once(f))
    t = {k: float(np.median(v)) for k, v in runs.items()}
    mem = {k: f.lower(z).compile().memory_analysis() for k, f in fns.items()}
    steps = fit.model.n_frames * fit.scene.steps_per_frame
    out = dict(n_fluid=fit.scene.n_fluid, steps=steps, precision=fit.scene.precision,
               seconds=t, rounds=runs, compile_s=compile_s,
               ratio_reverse=t["reverse"] / t["forward"],
               ratio_forward_mode=t["forward_mode"] / t["forward"],
               temp_MB={k: m.temp_size_in_bytes / 2**20 if m else None for k, m in mem.items()})
    if mem["reverse"]:
        out["reverse_temp_MB_per_step"] = out["temp_MB"]["reverse"] / steps
    print(json.dumps(out))
    print("\n| particles | steps | forward (s) | value_and_grad, reverse (s) | ratio | forward mode (s) "
          "| ratio | reverse memory (MB) | per step (MB) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| {out['n_fluid']} | {steps} | {t['forward']:.2f} | {t['reverse']:.2f} | "
          f"{out['ratio_reverse']:.2f} | {t['forward_mode']:.2f} | {out['ratio_forward_mode']:.2f} | "
          f"{out['temp_MB']['reverse'] or float('nan'):.0f} | "
          f"{out.get('reverse_temp_MB_per_step', float('nan')):.3f} |")


if __name__ == "__main__":
    main()
