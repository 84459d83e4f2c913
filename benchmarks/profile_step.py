"""Where a step's time goes: the dam-break step split into its parts, per particle.

    python benchmarks/profile_step.py [--case dam_break] [--dp 0.02] [--steps 200] [--from-time T]
        [--set KEY=VALUE ...]

--from-time T profiles the flow at t = T (run there first, the list allocated for that state)
instead of at rest: a developed flow rebuilds more often and fills its cells unevenly.

Times (medians of 3, each part in its own compiled scan of `--steps` repetitions):
  - the whole step of the case's own scheme (the shipped dam break: velocity Verlet + Fourtakas,
    one rate evaluation; `--set integrator='"predictor_corrector"'` for the paper's two) with its
    neighbour update check;
  - one rate evaluation with every term of the scene, then with one term switched off at a time
    (the difference is that term's cost) and with all optional terms off;
  - the pair geometry alone (gathers, distances, kernel and its gradient);
  - one neighbour-list rebuild (forced; sphjax's and jax-md's own), and the per-step rebuild
    check without a rebuild;
  - rebuilds per step over the whole run of the case (how often the Verlet skin is exhausted).
Prints JSON lines and a Markdown table; asserts nothing.
"""
import argparse
import dataclasses

import jax
import jax.numpy as jnp
from _common import emit, print_rows, time_call

from sphjax import case, pairs, rollout
from sphjax.neighbors import without_sublists
from sphjax.step import make_rates, make_step, neighbor_search

OPTIONAL = ("xsph", "artificial_viscosity", "laminar_viscosity", "wall_pressure")


def per_particle(t, steps, n):
    return 1e6 * t / (steps * n)


def rebuild_rate(scene, particles, params):
    """Fraction of steps that rebuilt the list over the whole run (reference positions change
    exactly when jax-md rebuilds)."""
    step = make_step(scene, particles)
    search = neighbor_search(scene)
    state = rollout.initial_state(scene, particles)
    nbrs = search.allocate(state.position)
    state = step.prime(state, params, nbrs)  # a one-evaluation scheme carries its rates

    @jax.jit
    def chunk(st, nb):
        def body(c, _):
            s, n, count = c
            s, n2, _ = step(s, params, n)
            moved = jnp.any(n2.reference_position != n.reference_position)
            return (s, n2, count + moved), None
        return jax.lax.scan(body, (st, nb, 0), None, length=scene.steps_per_frame)[0]

    total = 0
    for _ in range(scene.n_frames):
        state, nbrs, count = chunk(state, nbrs)
        total += int(count)
    return total / (scene.n_frames * scene.steps_per_frame)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", default="dam_break")
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--set", action="append", default=[], help="case overrides, KEY=VALUE")
    ap.add_argument("--from-time", type=float, default=0.0)
    a = ap.parse_args()
    scene, particles, params = case.build(case.load(a.case, [f"dp={a.dp}", *a.set]))
    nf, S = scene.n_fluid, a.steps
    state = rollout.initial_state(scene, particles)
    search = neighbor_search(scene)
    nbrs = search.allocate(state.position)
    if a.from_time > 0:
        step = make_step(scene, particles)
        n = int(round(a.from_time / scene.dt))
        state, _, _ = jax.jit(lambda s, p, nb: rollout.scan_steps(step, s, p, nb, n)[0])(
            state, params, nbrs)
        nbrs = search.allocate(state.position)
        state = state.replace(rates=None)  # primed again from this state
    rows = []

    def add(part, t, note=""):
        row = dict(case=a.case, dp=a.dp, n_fluid=nf, capacity=int(nbrs.idx.shape[1]), part=part,
                   us_per_particle=per_particle(t, S, nf), note=note)
        rows.append(row)
        emit(row)

    step = make_step(scene, particles)
    run = jax.jit(lambda s, p, nb: rollout.scan_steps(step, s, p, nb, S)[0])
    add(f"whole step (from t = {a.from_time:g} s)", time_call(run, state, params, nbrs)[1])

    y = (state.position[:nf], state.velocity[:nf], state.density[:nf])

    def rates_cost(sc):
        rates = make_rates(sc, particles)
        nudge = lambda c, k: jax.tree.map(lambda u, du: u + 1e-12 * du, c,
                                          rates(c, state.time, params, nbrs)[0])
        f = jax.jit(lambda y: jax.lax.scan(lambda c, k: (nudge(c, k), None), y, jnp.arange(S))[0])
        return time_call(f, y)[1]

    add("one rate evaluation, every term", rates_cost(scene))
    on = [f for f in OPTIONAL if getattr(scene, f)]
    for f in on:
        add(f"  ... without {f}", rates_cost(dataclasses.replace(scene, **{f: False})))
    add("  ... without all of them", rates_cost(dataclasses.replace(scene, **{f: False for f in on})),
        "pairs + EOS + continuity + pressure + repulsion + gravity")

    rest = state.position[nf:]
    def geom(c):
        pr = pairs.build(jnp.concatenate([c, rest]), state.velocity, nbrs.idx, n_fluid=nf, h=scene.h)
        f = pr.f_over_r
        return c + 1e-12 * jnp.stack([jnp.sum(f * pr.rx, 1), jnp.sum(f * pr.ry, 1)], -1)
    f = jax.jit(lambda p: jax.lax.scan(lambda c, k: (geom(c), None), p, jnp.arange(S))[0])
    add("pair geometry alone", time_call(f, state.position[:nf])[1])

    kick = 0.51 * scene.skin  # alternate by more than skin/2: every update rebuilds
    upd = jax.jit(lambda pos, nb: jax.lax.scan(
        lambda c, k: (search.update(pos + (k % 2) * kick, c), None), nb, jnp.arange(S))[0])
    add("neighbour rebuild (forced)", time_call(upd, state.position, nbrs)[1],
        "sphjax's build from jax-md's cell list (neighbors.py)")

    own = jax.jit(lambda pos, nb: jax.lax.scan(  # jax-md's own Dense build, for comparison
        lambda c, k: (search.jax_md_rebuild(search._shift(pos + (k % 2) * kick), c), None), nb,
        jnp.arange(S))[0])
    plain = without_sublists(nbrs)  # it builds no sub-lists
    add("  ... jax-md's own Dense build (forced)", time_call(own, state.position, plain)[1],
        "without the sub-lists")
    chk = jax.jit(lambda pos, nb: jax.lax.scan(
        lambda c, k: (search.update(pos, c), None), nb, jnp.arange(S))[0])
    add("neighbour check, no rebuild", time_call(chk, state.position, nbrs)[1])

    frac = rebuild_rate(scene, particles, params)
    emit(dict(case=a.case, dp=a.dp, rebuilds_per_step=frac))
    print_rows(rows, [("part", lambda r: r["part"]),
                      ("us per fluid particle", lambda r: f"{r['us_per_particle']:.3f}"),
                      ("note", lambda r: r["note"])])
    print(f"\nrebuilds per step over the whole run ({scene.n_frames * scene.steps_per_frame} "
          f"steps): {frac:.3f}  (N = {nf} fluid, neighbour capacity {nbrs.idx.shape[1]})")


if __name__ == "__main__":
    main()
