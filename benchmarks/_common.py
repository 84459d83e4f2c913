"""Shared by the benchmark scripts: timing compiled calls (alone or in alternated rounds), a
compiled chunk of steps, and printing the Markdown table."""
import json
import time

import jax
import numpy as np


def time_call(f, *args, repeats: int = 3, result: bool = False):
    """(first call s, median of `repeats` later calls s); the first includes compilation. With
    result=True, (first, median, the last call's output): no extra call to read what it gave."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(*args))
        runs.append(time.perf_counter() - t0)
    return (first, float(np.median(runs))) + ((out,) if result else ())


def alternated(calls, rounds: int):
    """{name: [seconds of each round]}: every round calls each of `calls` (name -> a function of
    no arguments) once, in turn, so that a slow spell of the machine falls on all of them alike."""
    times = {k: [] for k in calls}
    for _ in range(rounds):
        for k, call in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(call())
            times[k].append(time.perf_counter() - t0)
    return times


def gradient_on_one_device(fit):
    """The fit's forward-mode gradient (cost and its derivative along each parameter) as one
    vmapped program on one device: `Fit._vg_fn` before its tangents were spread over the devices
    (calibrate/spread.py), to time the spread against."""
    import jax.numpy as jnp

    cost = lambda z: fit._cost_aux(z, fit.data, tangent=True)[0]  # noqa: E731
    return jax.jit(lambda z: jax.vmap(lambda v: jax.jvp(cost, (z,), (v,)))(
        jnp.eye(z.shape[0], dtype=z.dtype)))


def compiled_chunk(scene, particles, params, steps: int):
    """(call, nbrs): `steps` steps of the scene from its initial state (a one-evaluation scheme's
    first rates taken before, outside the timing) as one compiled lax.scan, compiled here;
    call() runs it again from the same state. nbrs: the neighbour list it starts from."""
    from sphjax import rollout
    from sphjax.step import make_step, neighbor_search

    step = make_step(scene, particles)
    state = rollout.initial_state(scene, particles)
    nbrs = neighbor_search(scene).allocate(state.position)
    state = step.prime(state, params, nbrs)
    run = jax.jit(lambda s, p, nb: rollout.scan_steps(step, s, p, nb, steps)[0])
    jax.block_until_ready(run(state, params, nbrs))   # compiles
    return (lambda: run(state, params, nbrs)), nbrs


def print_rows(rows, columns, title=None, file=None):
    """JSON lines were printed as measured; here the table: columns = [(header, format fn)],
    under its title when given, to file (default stdout)."""
    if title:
        print(title, file=file)
    print("\n| " + " | ".join(h for h, _ in columns) + " |", file=file)
    print("|" + "---|" * len(columns), file=file)
    for r in rows:
        print("| " + " | ".join(fmt(r) for _, fmt in columns) + " |", file=file)


def emit(row):
    print(json.dumps(row), flush=True)
