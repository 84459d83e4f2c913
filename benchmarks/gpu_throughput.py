"""GPU throughput table (float32): the forward dam-break step at N fluid particles from 1e4 to
4e6 (the case's 1 m x 2 m column at dp = sqrt(2 m^2 / N), the 6 m x 3 m tank unchanged),
value_and_grad at 1e5, and a 64-member lab-case ensemble. Run by benchmarks/gpu.sh.

    python benchmarks/gpu_throughput.py [--cpu-small] [--n 1e4 1e5 ...] [--steps 100]
                                        [--budget-s S]

--cpu-small: the same benchmark at N <= 2e4 and 8 members, so that it runs on a CPU.
Forward: one compiled chunk (`rollout.make_chunk`, a lax.scan of --steps steps: no host sync
inside it, checked below on its jaxpr), the median of 3 calls after the compiling one; the
neighbour list must not overflow in it. value_and_grad: benchmarks/throughput.py's measure (the
kinetic energy after the steps wrt alpha, checkpointed). Ensemble: `simulate_ensemble` (one
host check per output frame), timed after its first, compiling, frame. Prints JSON lines, then
the Markdown table; asserts nothing but the absence of host syncs. A row that fails (out of
memory, say) is listed with its error and the others still run; with --budget-s, no row starts
after that many seconds (those left are listed as skipped). The forward rows above 1e6
particles run last.
"""
import argparse
import math
import os
import time
import traceback

import jax
import numpy as np
from _common import emit, print_rows, time_call

COLUMN_AREA = 2.0  # m^2, the dam_break case's water column
HOST_SYNC = ("callback", "outfeed", "infeed", "debug_print")  # primitives that stop the device
LARGE_N = 1e6  # forward rows above this run after the others


def dp_for(n: float) -> float:
    """Particle spacing giving ~n fluid particles in the dam-break column, m."""
    return math.sqrt(COLUMN_AREA / n)


def host_syncs(fn, *args) -> list[str]:
    """Host-syncing primitives (callbacks, debug prints, in/outfeed) anywhere in the jaxpr of fn(*args),
    inner jaxprs (scan, cond, jit) included; empty: none."""
    found = []

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            if any(p in eqn.primitive.name for p in HOST_SYNC):
                found.append(eqn.primitive.name)
            for sub in _inner_jaxprs(eqn.params):
                walk(sub)

    walk(jax.make_jaxpr(fn)(*args).jaxpr)
    return found


def _inner_jaxprs(params) -> list:
    """The jaxprs inside an equation's params (a scan's body, a cond's branches, a jit's or a
    checkpoint's jaxpr), found by their `eqns`: no JAX-internal helper, so that a GPU machine's
    other JAX version walks them too."""
    found = []
    for v in params.values():
        for x in v if isinstance(v, (tuple, list)) else (v,):
            inner = getattr(x, "jaxpr", x)
            if hasattr(inner, "eqns"):
                found.append(inner)
    return found


def forward(n: float, steps: int) -> dict:
    from sphjax import case, rollout
    from sphjax.neighbors import overflowed
    from sphjax.step import make_step, neighbor_search

    scene, particles, params = case.build(case.load("dam_break", [f"dp={dp_for(n)!r}"]))
    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    # a one-evaluation scheme's first rates, compiled (eagerly, a GPU compiles op by op)
    state = jax.jit(step.prime, static_argnames="fresh")(state, params, nbrs, fresh=True)
    chunk = rollout.make_chunk(step, steps)
    syncs = host_syncs(chunk, state, params, nbrs)
    if syncs:
        raise SystemExit(f"the forward chunk syncs to the host: {syncs}")
    first, t, (_, new_nbrs, rep, _) = time_call(chunk, state, params, nbrs, result=True)
    mem = _memory(chunk, state, params, nbrs)
    return dict(case="dam_break", mode="forward", n_fluid=scene.n_fluid, members=1,
                steps=steps, dp=scene.dp, step_ms=1e3 * t / steps, compile_s=first - t,
                particle_steps_per_s=scene.n_fluid * steps / t,
                temp_MB=mem.temp_size_in_bytes / 2**20 if mem else None,
                overflow=overflowed(new_nbrs), unstable=int(rep["first_bad_step"]) >= 0)


def _memory(fn, *args):
    """XLA's memory accounting of fn's compiled program, or None where this JAX's backend gives
    none or fails to (the row's timings are kept either way)."""
    try:
        return fn.lower(*args).compile().memory_analysis()
    except Exception:  # noqa: BLE001 - an accounting, not a measurement: the row goes on
        traceback.print_exc()
        return None


def value_and_grad(n: float, steps: int) -> dict:
    from throughput import measure

    r = measure(dp_for(n), steps, "float32", True)
    return dict(case="dam_break", mode="value_and_grad", n_fluid=r["n_fluid"], members=1,
                steps=steps, dp=r["dp"], step_ms=1e3 * r["n_fluid"] / r["particle_steps_per_s"],
                compile_s=r["compile_s"], particle_steps_per_s=r["particle_steps_per_s"],
                temp_MB=r["temp_MB"])


def lab_ensemble(members: int, dp: float, frames: int) -> dict:
    from sphjax import case, ensemble

    t_end = frames * case.load("lab_gate", [f"dp={dp}"])["output_interval"]
    speeds = list(np.linspace(0.3, 1.2, members))
    cfgs, _, _ = ensemble.members("lab_gate", [f"dp={dp}", f"t_end={t_end!r}"],
                                  [("gate.speed", speeds)])
    scene, particles, params = ensemble.batch(cfgs)
    out = ensemble.simulate_ensemble(scene, particles, params, progress=False)
    timed_steps = (scene.n_frames - 1) * scene.steps_per_frame
    t = out["wall_s"] - out["first_chunk_s"]
    return dict(case="lab_gate", mode="ensemble", n_fluid=scene.n_fluid, members=members,
                steps=timed_steps, dp=dp, step_ms=1e3 * t / timed_steps,
                compile_s=out["first_chunk_s"] - t / (scene.n_frames - 1),
                particle_steps_per_s=members * scene.n_fluid * timed_steps / t, temp_MB=None,
                devices=out["devices"], reallocations=out["reallocations"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cpu-small", action="store_true", help="N <= 2e4, 8 members (a CPU)")
    ap.add_argument("--n", type=float, nargs="+", help="forward N (fluid particles)")
    ap.add_argument("--steps", type=int, help="steps per timed chunk")
    ap.add_argument("--grad-n", type=float)
    ap.add_argument("--members", type=int)
    ap.add_argument("--lab-dp", type=float)
    ap.add_argument("--budget-s", type=float,
                    help="seconds from the start (gpu.sh's, else this script's): no row starts "
                         "that would not end within them, by the last row's time")
    ap.add_argument("--table", help="the Markdown table, written again after every row")
    a = ap.parse_args()
    small = dict(n=[5e3, 1e4, 2e4], steps=20, grad_n=5e3, members=8, lab_dp=0.02)
    full = dict(n=[1e4, 1e5, 1e6, 2e6, 4e6], steps=100, grad_n=1e5, members=64, lab_dp=0.007)
    cfg = {k: v if getattr(a, k) is None else getattr(a, k)
           for k, v in (small if a.cpu_small else full).items()}
    dev = jax.devices()[0]
    print(f"devices: {jax.devices()}  ({dev.platform}, {dev.device_kind}), jax {jax.__version__}")
    def fwd(n):
        return dict(case="dam_break", mode="forward", n=n), lambda: forward(n, cfg["steps"])

    # the forward rows above 1e6 particles last: a process-level abort there (the host's memory,
    # an XLA check) then costs no other row
    todo = [fwd(n) for n in cfg["n"] if n <= LARGE_N]
    todo.append((dict(case="dam_break", mode="value_and_grad", n=cfg["grad_n"]),
                 lambda: value_and_grad(cfg["grad_n"], cfg["steps"])))
    todo.append((dict(case="lab_gate", mode="ensemble", members=cfg["members"], dp=cfg["lab_dp"]),
                 lambda: lab_ensemble(cfg["members"], cfg["lab_dp"], frames=3)))
    todo += [fwd(n) for n in cfg["n"] if n > LARGE_N]
    def table(rows, out=None):
        title = (f"{dev.device_kind} ({dev.platform}), jax {jax.__version__}, float32; no host "
                 f"sync inside a forward chunk (checked on its jaxpr)")
        print_rows(rows, COLUMNS, title=title, file=out)

    def each_row(rows):  # the table so far, on disk: a run cut off by its lease keeps it
        if a.table:
            with open(a.table, "w") as out:
                table(rows, out)

    rows = measure_rows(todo, a.budget_s, on_row=each_row)
    print()
    table(rows)


COLUMNS = [("case", lambda r: r["case"]), ("mode", lambda r: r["mode"]),
           ("fluid particles", lambda r: _fmt(r, "n_fluid", "{:,}")),
           ("members", lambda r: _fmt(r, "members", "{}")),
           ("dp (m)", lambda r: _fmt(r, "dp", "{:.3g}")),
           ("steps timed", lambda r: _fmt(r, "steps", "{}")),
           ("ms / step", lambda r: _fmt(r, "step_ms", "{:.3g}")),
           ("fluid particle-steps/s", lambda r: _fmt(r, "particle_steps_per_s", "{:.3g}")),
           ("compile (s)", lambda r: _fmt(r, "compile_s", "{:.1f}")),
           ("temp memory (MB)", lambda r: _fmt(r, "temp_MB", "{:.0f}")),
           ("row wall (s)", lambda r: _fmt(r, "wall_s", "{:.0f}")),
           ("note", lambda r: _note(r))]


def measure_rows(todo, budget_s=None, on_row=None, started=None) -> list[dict]:
    """Each (what, measure) in turn, its row printed as soon as it is measured (and on_row(rows)
    called). A row that fails (out of memory, an error of this JAX) is kept with its error and
    the next one runs. budget_s: seconds from `started` (time.time(); default: gpu.sh's start,
    $GPU_SH_START, else now) within which every row must end (a lease has its limit): a row
    whose expected time (`_expected_s`: a forward row's from the last forward row, scaled by N;
    another's the last row's) would pass it is listed as skipped, and so is every row after."""
    rows = []
    if started is None:
        started = float(os.environ.get("GPU_SH_START", time.time()))
    last = {}  # "forward" and "any": (what, wall seconds) of the last such row measured
    for what, measure in todo:
        left = None if budget_s is None else budget_s - (time.time() - started)
        if left is not None and (left <= 0 or (last and _expected_s(last, what) > left)
                                 or (rows and "skipped" in rows[-1])):
            rows.append(dict(what, skipped=f"would end past the {budget_s:g} s budget"))
        else:
            t1 = time.perf_counter()
            try:
                row = measure()
            except Exception as ex:  # noqa: BLE001 - the table goes on; the error is its note
                traceback.print_exc()  # the whole of it in the log: a lease gets one try
                row = dict(what, error=f"{type(ex).__name__}: {ex}".splitlines()[0][:200])
            row["wall_s"] = time.perf_counter() - t1
            rows.append(row)
            last["any"] = (what, row["wall_s"])
            if what.get("mode") == "forward":
                last["forward"] = last["any"]
        emit(rows[-1])
        if on_row is not None:
            on_row(rows)
    return rows


def _expected_s(last, what) -> float:
    """A row's expected wall time: a forward row's from the last forward row's, scaled by N (the
    build, the list's allocation and the run all grow about linearly), another's the last row's."""
    if what.get("mode") == "forward" and "forward" in last:
        prev, wall = last["forward"]
        return wall * what["n"] / prev["n"] if prev.get("n") and what.get("n") else wall
    return last["any"][1]


def _fmt(row, key, spec):
    value = row.get(key)
    if key == "n_fluid" and value is None and "n" in row:
        return f"~{row['n']:,.0f}"
    return "-" if value is None else spec.format(value)


def _note(row):
    return " ".join(x for x in ("OVERFLOW" if row.get("overflow") else "",
                                "UNSTABLE" if row.get("unstable") else "",
                                f"{row['reallocations']} list reallocation(s) (a recompile may "
                                f"be in the timed frames)" if row.get("reallocations") else "",
                                f"failed: {row['error']}" if "error" in row else "",
                                f"skipped: {row['skipped']}" if "skipped" in row else "") if x)

if __name__ == "__main__":
    main()
