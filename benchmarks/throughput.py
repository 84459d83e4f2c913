"""Throughput and scaling: particle-steps/s of the dam-break step against N, float32 and
float64, forward and value_and_grad (of the kinetic energy after the steps, wrt alpha), with the
compile time and XLA's temporary-memory figure.

    python benchmarks/throughput.py [--dp 0.03 0.02 0.01 0.007 0.0045] [--steps 100] [--grad-max-n 25000]

Prints JSON lines and a Markdown table (median of 3 timed calls); asserts nothing.
"""
import argparse
import jax
import jax.numpy as jnp
from _common import emit, print_rows, time_call


def measure(dp, steps, precision, grad):
    from sphjax import case, observe, rollout
    from sphjax.step import make_step, neighbor_search

    cfg = case.load("dam_break", [f"dp={dp}", f'precision="{precision}"'])
    scene, particles, params = case.build(cfg)
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    nf = scene.n_fluid
    mass = jnp.asarray(particles.mass[:nf], state.density.dtype)

    def ek(alpha):
        (st, _, _), _ = rollout.scan_steps(step, state, params.replace(alpha=alpha), nbrs, steps,
                                           checkpoint=grad)
        return observe.kinetic_energy(st.velocity[:nf], mass)

    f = jax.jit(jax.value_and_grad(ek) if grad else ek)
    x = params.alpha
    first, t = time_call(f, x)
    compile_s = first
    mem = f.lower(x).compile().memory_analysis()
    return dict(dp=dp, n_fluid=nf, n_total=scene.n_total, precision=precision,
                mode="value_and_grad" if grad else "forward", steps=steps,
                particle_steps_per_s=nf * steps / t, compile_s=compile_s - t,
                temp_MB=(mem.temp_size_in_bytes / 2**20) if mem else None)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", type=float, nargs="+", default=[0.03, 0.02, 0.01, 0.007, 0.0045])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--grad-max-n", type=int, default=25000)
    a = ap.parse_args()
    rows = []
    for precision in ("float32", "float64"):
        jax.config.update("jax_enable_x64", precision == "float64")
        for dp in a.dp:
            for grad in (False, True):
                if grad and 2.0 / dp**2 > a.grad_max_n:
                    continue
                r = measure(dp, a.steps, precision, grad)
                rows.append(r)
                emit(r)
    print_rows(rows, [("fluid particles", lambda r: str(r["n_fluid"])), ("precision", lambda r: r["precision"]),
                      ("mode", lambda r: r["mode"]),
                      ("particle-steps/s", lambda r: f"{r['particle_steps_per_s']:.3g}"),
                      ("compile (s)", lambda r: f"{r['compile_s']:.1f}"),
                      ("temp memory (MB)", lambda r: "?" if r["temp_MB"] is None else str(round(r["temp_MB"])))])

if __name__ == "__main__":
    main()
