"""Rollouts. Inside jit: `scan_steps`, one `lax.scan` over the pure step with an observe hook.
On the host: `simulate`, the chunk loop (one chunk = one output frame) that checks the neighbour
list for overflow (reallocate with more room and redo the chunk), stops on instability naming
step, time and particle, hands every finished frame to a callback, and reports progress."""
from __future__ import annotations

import functools
import sys
import time as _time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import neighbors
from .state import Phase, State
from .progress import Rate, show_progress  # noqa: F401 (also sphjax.rollout's)
from .step import NEIGHBORS, inside_tank

MAX_REALLOCATIONS = 6  # in one frame
MAX_RUN_REALLOCATIONS = 16  # in a whole run: a list that outgrows its room frame after frame
# is packing particles ever closer (the shipped cases reallocate 0-2 times), and each
# reallocation recompiles the chunk: the run stops with Overflow instead of growing without end
# A checkpointed step saves its neighbour indices (step.saved_indices), so the backward pass
# recomputes the step's rates but not its list rebuild.
SAVE_NEIGHBORS = jax.checkpoint_policies.save_only_these_names(NEIGHBORS)


class Unstable(RuntimeError):
    """The run left the stable regime; the message names step, time, particle and the fix.
    exclusions: the particles excluded before it stopped (`simulate`'s records; none when
    exclusion is off). member: the ensemble member that stopped the batch (None: a run)."""
    exclusions = ()
    member = None


class Overflow(Unstable):
    """The neighbour list still overflowed after MAX_REALLOCATIONS reallocations in one frame:
    the run cannot go on, so it stops as an unstable one does (its frames kept)."""


class Interrupted(RuntimeError):
    """A run stopped on request (SIGTERM, Ctrl-C) after its frame `frame`, complete and
    written; the message reads "interrupted at t = ... s (why)"."""
    frame = 0
    exclusions = ()


def stop_if_requested(stop_requested, scene, k: int, time_of, talk: bool, stream,
                      exclusions=()) -> None:
    """After frame k: Interrupted if stop_requested() gives a reason (a signal's handler sets
    it) and frames are left to run; the progress line ended first (talk). time_of() -> the
    frame's time, s (asked only then: an ensemble's is gathered from its devices)."""
    reason = stop_requested() if stop_requested else None
    if reason and k < scene.n_frames:
        if talk:
            print(file=stream)
        stop = Interrupted(f"interrupted at t = {time_of():.6g} s ({reason})")
        stop.frame, stop.exclusions = k, list(exclusions)
        raise stop


def overflow_stop(scene, frame: int, nbrs, reallocations: int, member=None,
                  run_total: int = 0) -> Overflow:
    """The stop of frame `frame`, whose list still overflows at nbrs's room (the last one
    allocated for it) after `reallocations` tries. A list that outgrows 8 more slots per
    reallocation is packing particles ever closer: an instability starting, more often than
    too little room at the start."""
    who = "" if member is None else f"member {member}: "
    if run_total >= MAX_RUN_REALLOCATIONS:
        stop = Overflow(
            f"{who}neighbour list overflows again at frame {frame} (t = "
            f"{frame * scene.steps_per_frame * scene.dt:.5f} s) after {run_total} "
            f"reallocations in this run (at most {MAX_RUN_REALLOCATIONS}), now at "
            f"{neighbors.describe(nbrs)}: particles keep packing closer; lower `cfl` (now "
            f"{scene.cfl}) or dp, or raise `neighbors.capacity_multiplier` (now "
            f"{scene.capacity_multiplier:g}, at most 4) to start with more room")
        stop.member = member
        return stop
    stop = Overflow(
        f"{who}neighbour list still overflows at frame {frame} (t = "
        f"{frame * scene.steps_per_frame * scene.dt:.5f} s) after {reallocations} "
        f"reallocation(s), at {neighbors.describe(nbrs)}; raise "
        f"`neighbors.capacity_multiplier` (now {scene.capacity_multiplier:g}, at most 4), or, "
        f"as particles are packing closer, lower `cfl` (now {scene.cfl}) or dp")
    stop.member = member
    return stop


def scan_steps(step, state, params, nbrs, n_steps: int, *, observe=None, checkpoint=False):
    """Run `n_steps` steps with lax.scan. Returns ((state, nbrs, report), observations).

    report: min_dt_bound (), first_bad_step () int (-1: none), first_bad (): particle index,
    and without exclusion bad_at (4,): its x, y, |v| and density right after that step.
    With exclusion on (state.active set), a bad particle is excluded, not fatal: first_bad_step
    is then the first exclusion, and report["excluded"] holds, per fluid particle, the time
    (inf: not excluded in these steps), x, y, |v| and rho/rho0 at its exclusion.
    observe(state) -> pytree is stacked over steps (None: nothing is stored).
    checkpoint: wrap the step in jax.checkpoint (reverse-mode memory O(state) per step).
    A one-evaluation scheme's state is primed here when it carries no rates yet (step.prime).
    The time after step k is t0 + (k + 1) dt (the step's `dt`), not a sum of k + 1 dt: in float32
    the sum drifts, every addition rounded the same way (Birnbaum's 134,000 steps ended 0.031 s
    late at 25 s, and a gate would lift by the drifted time); a rollout of several scans rounds
    once per scan.
    """
    prime = getattr(step, "prime", None)
    if prime is not None:
        state = prime(state, params, nbrs)
    body_step = jax.checkpoint(step, policy=SAVE_NEIGHBORS) if checkpoint else step
    t0, dt = state.time, getattr(step, "dt", None)
    dt = None if dt is None else jnp.asarray(dt, t0.dtype)

    def body(carry, k):
        st, nb, rep = carry
        st, nb, diag = body_step(st, params, nb)
        if dt is not None:
            st = st.replace(time=t0 + (k + 1).astype(t0.dtype) * dt)
        newly = diag["bad"] & (rep["first_bad_step"] < 0)
        new_rep = dict(
            min_dt_bound=jnp.minimum(rep["min_dt_bound"], diag["dt_bound"]),
            first_bad_step=jnp.where(newly, k, rep["first_bad_step"]),
            first_bad=jnp.where(newly, diag["first_bad"], rep["first_bad"]),
        )
        if "bad_at" in rep:  # strict: the scan runs on past the bad step, so keep its place
            new_rep["bad_at"] = jnp.where(newly, _particle_at(st, diag["first_bad"]),
                                          rep["bad_at"])
        if "excluded" in rep:  # (Nf,) from the step, padded to the N rows of the report
            pad = lambda a: jnp.pad(a, (0, rep["excluded"]["time"].shape[0] - a.shape[0]))
            now = pad(diag["newly_excluded"])
            seen = dict(time=jnp.broadcast_to(st.time, now.shape),
                        **{key: pad(a) for key, a in diag["excluded_where"].items()})
            new_rep["excluded"] = {key: jnp.where(now, seen[key], a)
                                   for key, a in rep["excluded"].items()}
        out = observe(st) if observe is not None else None
        return (st, nb, new_rep), out

    dtype = state.density.dtype
    rep0 = dict(min_dt_bound=jnp.asarray(jnp.inf, dtype),
                first_bad_step=jnp.asarray(-1, jnp.int32), first_bad=jnp.asarray(0, jnp.int32))
    if state.active is None:
        rep0["bad_at"] = jnp.zeros(4, dtype)
    else:
        n = state.active.shape[0]
        rep0["excluded"] = {key: jnp.full((n,), jnp.inf if key == "time" else jnp.nan, dtype)
                            for key in ("time", "x", "y", "speed", "rho_ratio")}
    return jax.lax.scan(body, (state, nbrs, rep0), jnp.arange(n_steps, dtype=jnp.int32))


@functools.lru_cache(maxsize=16)
def make_chunk(step, n_steps: int, probes=None):
    """Jitted chunk: (state, params, nbrs) -> (state, nbrs, report, samples). Cached per step
    function, so runs that share a `step` (simulate(..., step=step)) share the compiled program.
    probes: sample(state, params) -> pytree (sphjax.probes), evaluated after every step; samples
    is that pytree stacked over the chunk's steps (None without probes)."""

    @jax.jit
    def chunk(state, params, nbrs):
        observe = (lambda st: probes(st, params)) if probes is not None else None
        (state, nbrs, rep), samples = scan_steps(step, state, params, nbrs, n_steps,
                                                 observe=observe)
        return state, nbrs, rep, samples

    return chunk


def _hand_probes(on_probes, scene, k, samples, n: int):
    """The first n steps' samples of frame k's chunk, with their times t = step dt."""
    first = (k - 1) * scene.steps_per_frame + 1
    on_probes(scene.dt * np.arange(first, first + n),
              jax.tree.map(lambda a: np.asarray(a)[:n], jax.device_get(samples)))


def initial_state(scene, particles) -> State:
    """The state at t = 0; `active` all true when the scene excludes stray particles
    (scene.stop_after_excluded > 0), else None (a bad particle stops the run)."""
    dt = jnp.dtype(scene.precision)
    active = jnp.ones(scene.n_total, bool) if scene.stop_after_excluded > 0 else None
    return State(position=jnp.asarray(particles.position, dt),
                 velocity=jnp.asarray(particles.velocity, dt),
                 density=jnp.asarray(particles.density, dt),
                 time=jnp.asarray(0.0, dt), active=active)


def _particle_at(state: State, i):
    """(4,): particle i's x, y, |v| and density."""
    return jnp.stack([state.position[i, 0], state.position[i, 1],
                      jnp.linalg.norm(state.velocity[i]), state.density[i]])


def describe_bad(scene, particles, index: int, step_no: int, t: float, at) -> str:
    """The message of a bad particle: `index`, flagged at step `step_no` (time t), at = its
    report's bad_at (x, y, |v|, density right after that step)."""
    i = int(index)
    x, y, speed, rho = (float(a) for a in np.asarray(at))
    phase = Phase(int(particles.phase[i])).name.lower()
    out = np.isfinite(x + y) and not inside_tank(x, y, scene.tank, scene.dp)
    left = "has left the tank and " if out else ""
    top = _above_top(scene, x, y)
    return (f"unstable at step {step_no} (t = {t:.5f} s): particle {i} ({phase}) at "
            f"x = {x:.4g} m, y = {y:.4g} m {left}has |v| = {speed:.4g} m/s, "
            f"rho/rho0 = {rho / particles.rho0[i]:.4g}; {advice(scene, int(top), int(not top))}")


def _above_top(scene, x, y) -> bool:
    """Out through the tank's open top (not through a wall or the floor): a splash, which a
    taller tank keeps, not a sign of a time step that is too long."""
    return bool(scene.tank is not None and np.isfinite(x + y) and y >= scene.tank[1]
                and inside_tank(x, 0.0, scene.tank, scene.dp))


def advice(scene, top: int, rest: int) -> str:
    """What to change after a stop with `top` bad particles out through the tank's open top
    (a taller tank) and `rest` others (a shorter time step or more damping)."""
    fixes = []
    if top:
        who = ("the particle" if top + rest == 1 else f"all {top}" if not rest
               else f"{top} of the {top + rest}")
        fixes.append(f"raise `tank.height` (now {scene.tank[1]:g} m: the tank has no lid and "
                     f"{who} left through its top)")
    if rest or not top:
        fixes.append(f"lower `cfl` (now {scene.cfl}) or dp, or raise `c0`/`alpha`")
    return "; ".join(fixes)


def simulate(scene, particles, params, *, step=None, on_frame: Callable | None = None,
             progress: bool = True, stream=None, nbrs=None, probes=None,
             on_probes: Callable | None = None, start: dict | None = None,
             on_checkpoint: Callable | None = None, stop_requested: Callable | None = None,
             exclusions: list | None = None):
    """Run the scene to its last frame. Calls on_frame(k, state) for k = 0..n_frames.
    exclusions: a list that the records of excluded particles are appended to as they happen
    (the caller's: its on_frame sees them; default a new one). probes: sample(state, params) -> {name: value},
    sampled after every step inside the scan; on_probes(times (n,) s, {name: (n, ...)}) gets
    t = 0, then each finished frame's steps (`sphjax.probes.recorder` builds both and keeps
    every k-th step).

    start: a resume's carry (checkpoint.load: frame, state, nbrs, exclusions, counters): the
    run goes on after that frame, and neither t = 0 nor the frames before are handed on again.
    on_checkpoint(k, state, nbrs, exclusions, counters): after on_frame of every frame k >= 1,
    the carry to resume from (checkpoint.save). stop_requested() -> a reason or None, asked
    after each frame: a reason ends the run there with Interrupted (a signal's handler sets it).

    Returns a summary dict (steps, wall time, particle-steps/s, worst dt ratio, reallocations):
    the rate counts the frames that ran compiled programs only, so neither the first frame
    (first_chunk_s, compilation included) nor a frame whose list was reallocated
    (reallocation_s in all: its chunk run twice, the second time compiled anew) is in it.
    Raises Unstable (its subclass Overflow: a neighbour list that cannot be made to fit);
    frames already handed to on_frame are kept by the caller.
    nbrs: a neighbour list to start from (default: allocated from the initial state).
    """
    from .step import make_step, neighbor_search

    stream = sys.stderr if stream is None else stream
    step = step or make_step(scene, particles)
    search = neighbor_search(scene)
    chunk = make_chunk(step, scene.steps_per_frame, probes)
    state = initial_state(scene, particles) if start is None else start["state"]
    fresh = nbrs is None  # the list is allocated here, at these positions
    nbrs = start["nbrs"] if start is not None else (
        search.allocate(state.position) if nbrs is None else nbrs)
    prime = getattr(step, "prime", None)  # one-evaluation schemes: the rates at t = 0
    prime = (functools.partial(jax.jit(prime, static_argnames="fresh"), fresh=fresh)
             if prime is not None else (lambda s, p, nb: s))  # (jit of the step's own prime:
    # runs that share a step share its compiled program)
    counters = dict(reallocations=0, worst_dt_ratio=0.0)
    exclusions = [] if exclusions is None else exclusions
    if start is None:
        state0, state = state, prime(state, params, nbrs)
        if on_probes:
            on_probes(np.zeros(1), jax.tree.map(lambda a: np.asarray(a)[None],
                                                probes(state, params)))
        if on_frame:
            on_frame(0, state)
    else:  # the carry holds the rates and the list of its frame as they were
        counters.update(start["counters"])
        exclusions[:] = start["exclusions"]
    first = 1 if start is None else start["frame"] + 1
    n_realloc, worst_ratio, compile_s = counters["reallocations"], counters["worst_dt_ratio"], None
    counters_at_start = n_realloc
    t_start = _time.perf_counter()
    run_s, realloc_s, timed_frames = 0.0, 0.0, 0  # (the rate: frames that ran compiled code)
    rate = Rate(scene)
    for k in range(first, scene.n_frames + 1):
        t0, realloc0 = _time.perf_counter(), n_realloc
        for attempt in range(1, MAX_REALLOCATIONS + 2):
            new, new_nbrs, rep, samples = chunk(state, params, nbrs)
            bad_step = int(rep["first_bad_step"])
            # An overflowed chunk is redone first (its instability may be the missing pairs);
            # one that is still unstable with more room is reported as unstable.
            if not neighbors.overflowed(new_nbrs) or (bad_step >= 0 and attempt > 1):
                break
            if attempt > MAX_REALLOCATIONS or n_realloc >= MAX_RUN_REALLOCATIONS:
                stop = overflow_stop(scene, k, new_nbrs, attempt - 1, run_total=n_realloc)
                stop.exclusions = list(exclusions)  # kept in run.h5 as at any stop
                raise stop
            nbrs = search.grow(state.position, nbrs, new_nbrs.did_buffer_overflow, attempt)
            if k == 1:  # the first chunk's rates at t = 0 came from the overflowed list too
                state = prime(state0, params, nbrs)
            n_realloc += 1
            lead = "\n" if progress else ""  # never silent, --quiet too; off the progress line
            print(f"{lead}neighbour list overflow at frame {k}: reallocated with "
                  f"{neighbors.describe(nbrs)}, redoing the chunk", file=stream)
        dt_chunk = _time.perf_counter() - t0
        if compile_s is None:
            compile_s = dt_chunk
        elif n_realloc > realloc0:  # redone on a larger list, which compiled again
            realloc_s += dt_chunk
        else:
            run_s += dt_chunk
            timed_frames += 1
        rate.add(k - first + 1, dt_chunk, recompiled=n_realloc > realloc0)
        if bad_step >= 0 and "excluded" not in rep:
            if on_probes:  # the steps before the bad one are kept
                _hand_probes(on_probes, scene, k, samples, bad_step)
            step_no = (k - 1) * scene.steps_per_frame + bad_step + 1
            raise Unstable(describe_bad(scene, particles, int(rep["first_bad"]), step_no,
                                        step_no * scene.dt, rep["bad_at"]))
        if bad_step >= 0:
            try:
                _record_exclusions(scene, particles, rep["excluded"], exclusions, k, bad_step,
                                   stream)  # never silent, --quiet too
            except Unstable:
                if on_probes:
                    _hand_probes(on_probes, scene, k, samples, bad_step)
                raise
        state, nbrs = new, new_nbrs
        worst_ratio = max(worst_ratio, scene.dt / float(rep["min_dt_bound"]))
        if on_probes:
            _hand_probes(on_probes, scene, k, samples, scene.steps_per_frame)
        if on_frame:
            on_frame(k, state)
        counters = dict(reallocations=n_realloc, worst_dt_ratio=worst_ratio)
        if on_checkpoint:
            on_checkpoint(k, state, nbrs, exclusions, counters)
        if progress:
            show_progress(scene, k, rate, t_start, stream, excluded=len(exclusions), first=first)
        stop_if_requested(stop_requested, scene, k, lambda: float(state.time), progress, stream,
                          exclusions)
    n_steps = scene.n_frames * scene.steps_per_frame
    timed_steps = timed_frames * scene.steps_per_frame
    if progress:
        print(file=stream)
    return dict(
        steps=n_steps, steps_run=(scene.n_frames - first + 1) * scene.steps_per_frame,
        wall_s=_time.perf_counter() - t_start, first_chunk_s=compile_s,
        reallocation_s=realloc_s,  # the frames that reallocated: their chunk redone, compiled
        # in this process (`reallocations`: the whole run's, its resumes' included)
        reallocations_here=n_realloc - counters_at_start,
        particle_steps_per_s=(scene.n_fluid * timed_steps / run_s) if run_s > 0 else float("nan"),
        resumed_from_frame=None if start is None else start["frame"],
        worst_dt_ratio=worst_ratio, reallocations=n_realloc,
        neighbor_capacity=int(nbrs.idx.shape[1]), final_state=state,
        excluded=len(exclusions), exclusions=exclusions)


def _record_exclusions(scene, particles, excluded, records, frame, bad_step, stream):
    """Append the chunk's exclusions (particle, phase, time, place, why) to `records`, print
    them, and raise Unstable once more than scene.stop_after_excluded of the fluid is lost."""
    ex = {key: np.asarray(a) for key, a in excluded.items()}
    for i in np.flatnonzero(np.isfinite(ex["time"])):
        records.append(dict(particle=int(i), phase=Phase(int(particles.phase[i])).name.lower(),
                            time=float(ex["time"][i]), x=float(ex["x"][i]), y=float(ex["y"][i]),
                            speed=float(ex["speed"][i]), rho_ratio=float(ex["rho_ratio"][i])))
        if stream is not None:
            r = records[-1]
            print(f"\nexcluded particle {r['particle']} ({r['phase']}) at t = {r['time']:.5f} s, "
                  f"x = {r['x']:.4g} m, y = {r['y']:.4g} m, |v| = {r['speed']:.4g} m/s, "
                  f"rho/rho0 = {r['rho_ratio']:.4g} ({len(records)} excluded so far)", file=stream)
    limit = scene.stop_after_excluded * scene.n_fluid
    if len(records) > limit:
        first = next(r for r in records if r["particle"] == int(np.nanargmin(ex["time"])))
        step_no = (frame - 1) * scene.steps_per_frame + bad_step + 1
        top = sum(_above_top(scene, r["x"], r["y"]) for r in records)
        stop = Unstable(
            f"unstable at step {step_no} (t = {step_no * scene.dt:.5f} s): particle "
            f"{first['particle']} ({first['phase']}) at x = {first['x']:.4g} m, y = "
            f"{first['y']:.4g} m has |v| = {first['speed']:.4g} m/s, rho/rho0 = "
            f"{first['rho_ratio']:.4g}, the first of {len(records)} fluid particles excluded, "
            f"more than stop_after_excluded = {scene.stop_after_excluded:g} of {scene.n_fluid}; "
            f"{advice(scene, top, len(records) - top)}")
        stop.exclusions = list(records)
        raise stop
