"""Batched ensembles: many `Params` in one compiled, vmapped rollout, laid out over every
device of every process with jax.sharding (a 1-D `Mesh` over the ensemble axis).

Only `Params` fields can vary: a key that changes the compiled scene (dp, c0 through the time
step, a viscosity cap through the viscous limit, ...) is refused with a message. Multi-host:
every process calls `distributed.initialize` (jax.distributed.initialize) and then the same
`simulate_ensemble`; each feeds and computes the members of its own devices, host reads are
gathered from all processes (`to_host`), and the caller lets process 0 write (README,
tests/ensemble/test_multihost.py).
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import sys
import time as _time

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import case, checks, neighbors, rollout
from .case import CaseError
from .rollout import Rate, Unstable, describe_bad, initial_state, scan_steps, show_progress
from .step import make_step, neighbor_search

# case key -> Params field
PARAM_KEYS = {"alpha": "alpha", "beta": "beta", "eps_xsph": "eps_xsph", "water.mu": "mu_water",
              "gravity": "gravity", "wall.A": "wall_A", "sediment.mu_B": "mu_B",
              "sediment.tau_B": "tau_B", "sediment.mu_max": "mu_max", "sediment.mu_0": "mu_0",
              "sediment.cross_K": "cross_K", "sediment.cross_m": "cross_m", "sediment.K": "hb_K",
              "sediment.n": "hb_n", "sediment.m_reg": "hb_m", "gate.speed": "gate_speed", "physics.delta": "delta",
              "c0": "c0"}

AXIS = "ensemble"  # the mesh axis the members are laid out over
MEMBERS = "members"  # the vmap axis of the members on one device (inside the mesh's shard_map)


def parse_vary(spec: str) -> tuple[str, list[float]]:
    """KEY=a:b:n (n values, linear), KEY=log:a:b:n (log spacing), or KEY=v1,v2,... ."""
    if "=" not in spec:
        raise CaseError(f"--vary {spec!r}: expected KEY=a:b:n, KEY=log:a:b:n or KEY=v1,v2,...")
    key, text = (s.strip() for s in spec.split("=", 1))
    if key not in PARAM_KEYS:
        raise CaseError(f"--vary {key}: not a Params key; allowed: {', '.join(PARAM_KEYS)}")
    try:
        if ":" in text:
            parts = text.split(":")
            log = parts[0] == "log"
            if len(parts) != 3 + log:  # a fourth number is not ignored: it may be a typo
                raise ValueError
            a, b, n = (float(parts[log]), float(parts[1 + log]), int(parts[2 + log]))
            if n < 1 or (log and (a <= 0 or b <= 0)):
                raise ValueError
            values = list(np.geomspace(a, b, n) if log else np.linspace(a, b, n))
        else:
            values = [float(v) for v in text.split(",")]
    except (ValueError, IndexError):
        raise CaseError(f"--vary {spec!r}: expected a:b:n (n >= 1), log:a:b:n (a, b > 0) or "
                        f"v1,v2,...") from None
    return key, [float(v) for v in values]


def parse_varies(specs) -> list[tuple[str, list[float]]]:
    """Every --vary, each key once: a second --vary of a key would make a product of the key
    with itself, its members each run with only one of their two values."""
    varies = [parse_vary(v) for v in specs]
    if not varies:
        raise CaseError("--vary: give at least one, e.g. --vary gate.speed=0.2:1.2:8")
    keys = [k for k, _ in varies]
    for key in keys:
        if keys.count(key) > 1:
            raise CaseError(f"--vary {key}: given {keys.count(key)} times; give all its values "
                            f"in one, e.g. --vary {key}=v1,v2,v3")
    return varies


def members(cfg_source, overrides, varies) -> tuple[list[dict], list[str], np.ndarray]:
    """Validated configs of every member (outer product of the --vary ranges). A key both
    varied and --set is refused: the --vary would win without a word."""
    keys = [k for k, _ in varies]
    for o in overrides:
        key = o.split("=", 1)[0].strip()
        for k in keys:   # the key itself, or a table that holds it (--set 'sediment={...}')
            if k == key or k.startswith(key + "."):
                raise CaseError(f"--set {o.strip()} and --vary {k}: both give {k}, and each "
                                f"member runs at its --vary value; drop one of them")
    n = math.prod(len(v) for _, v in varies)
    base = case.load(cfg_source, overrides)  # before making n configs (a typo could ask 1e6)
    # each accelerator holds its share of the members; CPU devices share the host's memory
    share = jax.device_count() if jax.default_backend() != "cpu" else 1
    limit = share * checks.MAX_PARTICLES // (2 if base["precision"] == "float64" else 1)
    each = checks.particle_count(base)
    if n * each > limit:
        raise CaseError(f"--vary: {n} members of {each} particles each, "
                        f"over the {limit:.0e} particles that memory can hold together; vary "
                        f"fewer values")
    grid = np.array(list(itertools.product(*[v for _, v in varies])), float)
    cfgs = [case.load(cfg_source, [*overrides, *(f"{k}={float(v)!r}" for k, v in zip(keys, row))])
            for row in grid]
    return cfgs, keys, grid


def batch(cfgs):
    """(scene, particles, stacked Params) of members that share one compiled scene."""
    built = [case.build(c) for c in cfgs]
    scene, particles, _ = built[0]
    for (s, p, _), c in zip(built[1:], cfgs[1:]):
        same_particles = all(np.array_equal(getattr(p, f), getattr(particles, f))
                             for f in ("position", "density", "mass", "phase"))
        if s != scene or not same_particles:
            raise CaseError(_scene_change(cfgs[0], c, scene, s, same_particles))
    params = jax.tree.map(lambda *xs: jnp.stack(xs), *[b[2] for b in built])
    return scene, particles, params


def _scene_change(first, other, scene, other_scene, same_particles: bool) -> str:
    """The refusal of two members that need two compiled scenes, naming the varied keys, the
    two members' values of them and what differs: dt, the initial particles, or a physics term
    that one member's value leaves out (a 0 turns a term off: `scene.py`)."""
    keys = [k for k in PARAM_KEYS if other.get(k) != first.get(k)]
    values = lambda c: ", ".join(f"{k} = {c[k]:g}" for k in keys)  # noqa: E731
    if other_scene.dt != scene.dt:
        what, fix = (f"dt = {scene.dt:.3g} s against {other_scene.dt:.3g} s", "leave dt unchanged "
                     "(c0 sets it, sediment.mu_max through the viscous limit)")
    elif not same_particles:
        what, fix = ("their initial particles differ", "leave the initial particles unchanged "
                     "(c0 sets their hydrostatic density)")
    else:
        terms = [f"{f.name} {getattr(scene, f.name)} against {getattr(other_scene, f.name)}"
                 for f in dataclasses.fields(scene)
                 if getattr(scene, f.name) != getattr(other_scene, f.name)]
        what, fix = (f"the terms compiled differ: {'; '.join(terms)}", "keep every term on or "
                     "every member's off (a value of 0 leaves its term out): run such a member "
                     "on its own")
    return (f"--vary {', '.join(keys)}: {values(first)} and {values(other)} change the compiled "
            f"scene ({what}); vary only values that {fix}")


def ensemble_mesh():
    """A 1-D mesh over every device of every process (jax.devices() is global, ordered by
    process), so no process is left out; the members are padded to a multiple of its size."""
    return Mesh(np.array(jax.devices()), (AXIS,))


def shard(tree, mesh):
    """Lay the leading (ensemble) axis of every host array of `tree` over the mesh. Each process
    puts only the rows of its own devices (the same host value is expected on every process)."""
    sh = NamedSharding(mesh, PartitionSpec(AXIS))

    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sh, lambda index: x[index])

    return jax.tree.map(put, tree)


def to_host(tree):
    """Every leaf of a (sharded, possibly multi-process) pytree as a whole numpy array, on every
    process. A collective: every process must call it at the same point."""
    return multihost_utils.process_allgather(tree, tiled=True)


def _stack(tree, n):
    """Host copies of `tree` broadcast along a new leading axis of length n (no copy made)."""
    return jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)), tree)


def _pad(tree, n):
    """Pad the leading axis to n rows by repeating the last member (its copies change nothing:
    the batch's shared decisions, the rebuild pmax and the overflow check, see it twice)."""
    return jax.tree.map(lambda x: np.concatenate([np.asarray(x)] + [np.asarray(x)[-1:]] *
                                                 (n - len(x))), tree)


def _rows(tree, n):
    return jax.tree.map(lambda x: x[:n], tree)


def simulate_ensemble(scene, particles, params, *, on_frame=None, progress=True,
                      stream=None, mesh=None, start=None, on_checkpoint=None,
                      stop_requested=None):
    """Run every member of a batched `params` (leading axis B) in one rollout.

    The members are laid out over `mesh` (default: every device of every process), padded to a
    multiple of its size; each device runs its own as one vmapped rollout (a `jax.shard_map`:
    nothing but the host's per-chunk gather crosses the devices; the members of a device
    rebuild their lists together). On this 2-core CPU, 8 lab-case members on two CPU devices
    (`sphjax ensemble` makes one per core, sphjax.distributed.cpu_devices) took 0.82 of one
    device's time (BENCHMARKS "Ensemble vs sequential runs"). on_frame(k, states) gets the batched State of frame k as numpy arrays
    (B members, gathered from every process): pass it on every process or on none, and let
    one process (jax.process_index() == 0) write files. One neighbour capacity serves the
    batch; an overflow in any member reallocates for all and redoes the chunk. Returns a
    summary: final_states (host, B members), sharded_states (on the devices, padded rows
    included), local_members (the member indices this process computed), devices, processes,
    reallocations and neighbor_capacity (K at the end).
    start, on_checkpoint(k, states, nbrs, counters), stop_requested: as rollout.simulate's (a
    resume's carry of every member; on_checkpoint gets host copies of the B members' states and
    lists, on every process: let one write).
    """
    n_b = int(jax.tree.leaves(params)[0].shape[0])
    stream = sys.stderr if stream is None else stream  # now: a caller may have replaced it
    mesh = mesh or ensemble_mesh()
    n_pad = -(-n_b // mesh.devices.size) * mesh.devices.size
    # each device runs its members as one vmapped rollout (a shard_map: nothing crosses the
    # devices), whose gathers take one flat index (pairs.take)
    step = make_step(scene, particles, axis_name=MEMBERS)
    search = neighbor_search(scene)
    rank0 = jax.process_index() == 0
    per_device = lambda f: jax.jit(jax.shard_map(  # noqa: E731
        jax.vmap(f, axis_name=MEMBERS), mesh=mesh, in_specs=PartitionSpec(AXIS),
        out_specs=PartitionSpec(AXIS), check_vma=False))

    def one(s, p, nb):
        (s, nb, rep), _ = scan_steps(step, s, p, nb, scene.steps_per_frame)
        # the few numbers the host needs per member, gathered in one collective per chunk
        rep.update(overflow=nb.did_buffer_overflow, occupancy=jnp.sum(nb.idx < scene.n_total))
        return s, nb, rep

    chunk = per_device(one)

    # Members do not exclude stray particles: a bad particle in any member stops the batch
    # (single runs exclude, rollout.simulate).
    state0 = initial_state(scene, particles).replace(active=None)
    params = shard(_pad(params, n_pad), mesh)
    # one-evaluation schemes: each member's rates at t = 0, with the list allocated at its start
    prime = per_device(functools.partial(step.prime, fresh=True))
    first, n_realloc = 1, 0
    if start is None:
        states = shard(_stack(state0, n_pad), mesh)
        shared = search.allocate(state0.position)  # one member's list, for all of them
        nbrs = shard(_stack(shared, n_pad), mesh)
        states0, states = states, prime(states, params, nbrs)
        if on_frame:
            on_frame(0, _rows(to_host(states), n_b))
    else:  # the members' carry as the checkpoint kept it, on this mesh
        states, nbrs = shard(_pad(start["state"], n_pad), mesh), shard(_pad(start["nbrs"], n_pad), mesh)
        shared = jax.tree.map(lambda a: a[0], start["nbrs"])
        first, n_realloc = start["frame"] + 1, int(start["counters"].get("reallocations", 0))
    t_start, first_s = _time.perf_counter(), None
    rate, talk = Rate(scene), progress and rank0
    for k in range(first, scene.n_frames + 1):
        t0, realloc0 = _time.perf_counter(), n_realloc
        for attempt in range(1, rollout.MAX_REALLOCATIONS + 2):  # read now: one setting
            new, new_nbrs, rep = chunk(states, params, nbrs)
            rep = to_host(rep)
            if not rep["overflow"].any():
                break
            worst = int(np.argmax(rep["occupancy"]))
            if attempt > rollout.MAX_REALLOCATIONS or n_realloc >= rollout.MAX_RUN_REALLOCATIONS:
                raise rollout.overflow_stop(scene, k, shared, attempt - 1, member=worst,
                                            run_total=n_realloc)
            # one member's list for all (each rebuilds from it where it has moved past the skin),
            # grown as a single run grows its own (NeighborSearch.grow), from what ran out in any
            # member: only the sub-lists when K and the cell list were enough
            shared = search.grow(jnp.asarray(to_host(states.position)[worst]),
                                 jax.tree.map(lambda a: jnp.asarray(a[worst]), to_host(nbrs)),
                                 rep["overflow"], attempt)
            nbrs = shard(_stack(shared, n_pad), mesh)
            if k == 1:
                states = prime(states0, params, nbrs)
            n_realloc += 1
            if rank0:  # as rollout.simulate says it: an overflow is never silent (--quiet too)
                lead = "\n" if talk else ""  # off the progress line
                print(f"{lead}neighbour list overflow at frame {k} (member {worst}): reallocated "
                      f"with {neighbors.describe(shared)} for all members, redoing the chunk",
                      file=stream)
        dt_chunk = _time.perf_counter() - t0
        if first_s is None:
            first_s = dt_chunk
        rate.add(k - first + 1, dt_chunk, recompiled=n_realloc > realloc0)
        bad = rep["first_bad_step"][:n_b]
        if (bad >= 0).any():
            b = int(np.argmax(bad >= 0))
            step_no = (k - 1) * scene.steps_per_frame + int(bad[b]) + 1
            stop = Unstable(f"member {b}: " + describe_bad(
                scene, particles, int(rep["first_bad"][b]), step_no, step_no * scene.dt,
                rep["bad_at"][b]))
            stop.member = b
            raise stop
        states, nbrs = new, new_nbrs
        if on_frame:
            on_frame(k, _rows(to_host(states), n_b))
        if on_checkpoint:
            on_checkpoint(k, _rows(to_host(states), n_b), _rows(to_host(nbrs), n_b),
                          dict(reallocations=n_realloc))
        if talk:
            show_progress(scene, k, rate, t_start, stream, members=n_b, first=first)
        rollout.stop_if_requested(stop_requested, scene, k,
                                  lambda: float(np.asarray(to_host(states.time))[0]), talk, stream)
    if talk:
        print(file=stream)
    wall = _time.perf_counter() - t_start
    local = sorted({i for s in states.position.addressable_shards
                    for i in range(*s.index[0].indices(n_pad)) if i < n_b})
    return dict(members=n_b, devices=int(mesh.devices.size), processes=jax.process_count(),
                local_members=local, wall_s=wall, first_chunk_s=first_s,
                reallocations=n_realloc, neighbor_capacity=int(nbrs.idx.shape[-1]),
                final_states=_rows(to_host(states), n_b), sharded_states=states)
