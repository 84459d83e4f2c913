"""Cost of one value_and_grad of a calibration loss relative to one forward rollout, and memory.

    python benchmarks/grad_cost.py [--dp 0.02] [--t-end 0.2] [--x64] [--fusions] [--cpu-devices N]

Lab case, loss = eq. 26 on sediment heights at x = 0.05, 0.14 m every 0.02 s, gradient with
respect to (mu_B, tau_B): by reverse mode through the checkpointed rollout (jax.value_and_grad)
and by forward mode (two tangents, what `Fit` uses for Adam with up to three parameters:
calibrate/evaluate.py FORWARD_GRAD_MAX), its tangents spread over the devices as `sphjax
calibrate` spreads them (calibrate/spread.py: a CPU device per core unless --cpu-devices says;
with more than one, also `forward_mode_one_device`, the same tangents vmapped on one device, as
before the spread). The forward and reverse mode run on the case's neighbour
list, forward mode on the same list with its wall sub-lists (`ForwardModel.nbrs0_ad`), as in a fit.
Memory: XLA's own accounting of the compiled programs
(temporary buffers), per step. The calls alternate over the repeats (medians). Prints JSON and a
Markdown row; asserts nothing. --fusions: instead of timing, the number of XLA fusions in each
compiled loop body (the step's is the largest; reverse mode has a forward and a backward sweep)
of the forward, one tangent, the fit's tangents and reverse mode: what the time follows here.
"""
import argparse
import collections
import json
import re

import jax
import jax.numpy as jnp
import numpy as np
from _common import alternated, gradient_on_one_device


def loop_fusions(hlo: str):
    """Fusions in each while-loop body of compiled HLO text, largest first, and the root ops'
    names (op_name metadata) of the largest body's fusions, counted."""
    comps, cur = {}, None
    for line in hlo.split("\n"):
        m = re.match(r"^(?:ENTRY )?%?(\S+) .*\{$", line)
        if m and not line.startswith(" "):
            cur = comps.setdefault(m.group(1), [])
        elif cur is not None and line.startswith("  "):
            cur.append(line)
    bodies = {m.group(1) for lines in comps.values() for x in lines
              if (m := re.search(r" while\(.*body=%?([\w.\-]+)", x))}
    count = {b: sum(" fusion(" in x for x in comps[b]) for b in bodies}
    roots = collections.Counter()
    for x in comps[max(count, key=count.get)] if count else []:
        if (m := re.search(r" fusion\(.*calls=%?([\w.\-]+)", x)):
            root = next(r for r in comps[m.group(1)] if "ROOT" in r)
            op = re.search(r'op_name="([^"]+)"', root)
            roots[op.group(1).rsplit("/", 1)[-1] if op else "?"] += 1
    return sorted(count.values(), reverse=True), dict(roots.most_common(8))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.2)
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fusions", action="store_true")
    ap.add_argument("--cpu-devices", type=int, default=None,
                    help="JAX CPU devices (default: one per core, as `sphjax calibrate`)")
    a = ap.parse_args()
    from sphjax.distributed import cpu_devices
    cpu_devices(a.cpu_devices)
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    from calibrate.fit import Fit
    from calibrate.twin import synthetic
    from sphjax import case

    over = [f"dp={a.dp}", f"t_end={a.t_end}"] + (['precision="float64"'] if a.x64 else [])
    cfg = case.load("lab_gate", over)
    obs = synthetic(cfg)
    fit = Fit(cfg, obs, ["sediment.mu_B", "sediment.tau_B"], bounds=[[0.05, 5.0], [5.0, 500.0]])
    z = np.asarray(fit.to_z([0.3, 60.0]))  # from the host: programs over several devices take it
    fns = dict(forward=jax.jit(lambda z: fit._cost_aux(z, fit.data)[0]),
               reverse=jax.jit(lambda z: fit._value_and_grad_reverse(z, fit.data)),
               forward_mode=jax.jit(lambda z: fit._value_and_grad_forward(z, fit.data)))
    if jax.local_device_count() > 1:
        fns["forward_mode_one_device"] = gradient_on_one_device(fit)
    if a.fusions:
        fns["one_tangent"] = jax.jit(lambda z: jax.jvp(
            lambda z: fit._cost_aux(z, fit.data, tangent=True)[0], (z,), (jnp.ones_like(z),)))
        for k, f in fns.items():
            bodies, roots = loop_fusions(f.lower(z).compile().as_text())
            print(json.dumps(dict(program=k, loop_body_fusions=bodies, step_fusion_roots=roots)))
        return
    calls = {k: (lambda f=f: f(z)) for k, f in fns.items()}
    compile_s = {k: v[0] for k, v in alternated(calls, 1).items()}   # the first call compiles
    runs = alternated(calls, a.repeats)
    t = {k: float(np.median(v)) for k, v in runs.items()}
    mem = {k: f.lower(z).compile().memory_analysis() for k, f in fns.items()}
    steps = fit.model.n_frames * fit.scene.steps_per_frame
    out = dict(n_fluid=fit.scene.n_fluid, steps=steps, precision=fit.scene.precision,
               devices=f"{jax.local_device_count()} {jax.default_backend()}", seconds=t,
               rounds=runs, compile_s=compile_s,
               ratio_reverse=t["reverse"] / t["forward"],
               ratio_forward_mode=t["forward_mode"] / t["forward"],
               ratio_forward_mode_one_device=t.get("forward_mode_one_device", np.nan) / t["forward"],
               # medians of the per-round ratios (the calls alternate: a slow spell hits both)
               round_ratios={k: float(np.median(np.array(v) / np.array(runs["forward"])))
                             for k, v in runs.items() if k != "forward"},
               temp_MB={k: m.temp_size_in_bytes / 2**20 if m else None for k, m in mem.items()})
    if mem["reverse"]:
        out["reverse_temp_MB_per_step"] = out["temp_MB"]["reverse"] / steps
    print(json.dumps(out))
    one = t.get("forward_mode_one_device", float("nan"))
    print("\n| particles | steps | devices | forward (s) | value_and_grad, reverse (s) | ratio "
          "| forward mode (s) | ratio | on one device (s) | ratio | reverse memory (MB) "
          "| per step (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    print(f"| {out['n_fluid']} | {steps} | {out['devices']} | {t['forward']:.2f} | "
          f"{t['reverse']:.2f} | {out['ratio_reverse']:.2f} | {t['forward_mode']:.2f} | "
          f"{out['ratio_forward_mode']:.2f} | {one:.2f} | {one / t['forward']:.2f} | "
          f"{out['temp_MB']['reverse'] or float('nan'):.0f} | "
          f"{out.get('reverse_temp_MB_per_step', float('nan')):.3f} |")


if __name__ == "__main__":
    main()
