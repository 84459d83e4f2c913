"""The differentiable forward model: Params -> predicted observations, through the whole
`lax.scan` rollout (one outer scan over output frames, each an inner scan of checkpointed steps).

Observations are predicted from the frames (every `output_interval`) by linear interpolation in
time; the observables are those of `sphjax.observe` (smooth column integrals, the foremost particle)
and the case's probes (`sphjax.probes`, the `probe:<column>` quantities; at the frames too, so a
short pressure peak needs a short output_interval).
The neighbour list is allocated outside the differentiated function with the case's headroom;
every evaluation returns its overflow flag, and the fit driver grows the list and redoes the
evaluation (calibrate/evaluate.py). (A fixed 2x headroom once cost every evaluation 2.6x: the pair
terms stream every slot.) `step_batched` is the step for a batch of Params in one vmapped
rollout (axis sphjax.ensemble.MEMBERS), whose members rebuild their neighbour lists together.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import Phase, observe, probes as probes_mod, rollout
from sphjax.case import CaseError
from sphjax.ensemble import MEMBERS
from sphjax.step import make_step, neighbor_search

from .observations import NEEDS_X, PROBE


def interpolation(t_obs, frame_times):
    """Linear interpolation in time: frame k (n_obs,) and weight a of frame k + 1, so that
    value(t) = (1 - a) series[k] + a series[k + 1]. (Gathered, not a dense weight matrix: a
    frame no observation uses cannot contaminate the others, even when it holds a NaN.)"""
    t_obs = np.asarray(t_obs, float)
    k = np.clip(np.searchsorted(frame_times, t_obs) - 1, 0, len(frame_times) - 2)
    a = (t_obs - frame_times[k]) / (frame_times[k + 1] - frame_times[k])
    return k, a


class ForwardModel:
    """forward(params) -> (predictions (n_obs,), aux dict(overflow, unstable, first_bad: the
    frame, its step, the particle and its (x, y, |v|, rho) of the first bad step, for the
    message))."""

    def __init__(self, scene, particles, obs, *, capacity_multiplier: float = 1.0,
                 window: float | None = None, probe_specs=(), probe_sample=None):
        """window: cut the gradient every `window` seconds (truncated backpropagation: each
        window's observations are differentiated through that window only), for long,
        chaotic rollouts whose full-horizon gradients explode (notebooks/calibration.ipynb: a
        collapse's exact derivative parts from its finite difference as the horizon grows).
        probe_specs, probe_sample: the case's [[probes]] (cfg["probes"]) and their
        `sphjax.probes.make_probes` sample function, for `probe:<column>` observations."""
        self.scene, self.particles, self.obs = scene, particles, obs
        nf = scene.n_fluid
        dtype = jnp.dtype(scene.precision)
        self.step = make_step(scene, particles)
        self.step_batched = make_step(scene, particles, axis_name=MEMBERS)
        # No exclusion in fits: a particle that would be excluded flags the evaluation (the
        # first_bad_step of the report), as an instability does.
        self.state0 = rollout.initial_state(scene, particles).replace(active=None)
        self.search = neighbor_search(scene)
        # The forward-mode programs' list (`forward(..., tangent=True)`: LM's Jacobian, Adam's
        # gradient, a directional derivative) has the wall sub-lists whatever their share: the
        # wall terms' tangents over every slot cost more than the sub-lists' own pass (the lab
        # case at dp 0.02: its forward-mode gradient 0.77-0.85, where the forward alone would
        # be 1.2x slower: BENCHMARKS "Gradient cost"), and no headroom beyond the 64 rows that
        # every sub-list gets: a tangent's cost follows the rows (the lab case at dp 0.02 over
        # 0.6 s: 320 rows instead of 448, its one-tangent program 0.87 of its time; its wall
        # rows only fall from t = 0, the Birnbaum slump's grow from 64 to 115, inside 128). A
        # run that outgrows them redoes itself with them grown (Evaluations._call).
        self.search_ad = dataclasses.replace(self.search, sublist_max_share=1.0,
                                             sublist_headroom=1.0)
        self.allocate(capacity_multiplier)
        frame_dt = scene.steps_per_frame * scene.dt
        self.n_frames = max(1, int(math.ceil(obs.t.max() / frame_dt - 1e-9)))
        frame_times = frame_dt * np.arange(self.n_frames + 1)
        self.window_frames = max(1, round(window / frame_dt)) if window else 0
        k, a = interpolation(obs.t, frame_times)
        self.k0, self.a1 = jnp.asarray(k), jnp.asarray(a, dtype)
        stations = sorted({float(x) for q, x in zip(obs.quantity, obs.x) if q in NEEDS_X})
        self.stations = jnp.asarray(stations if stations else [0.0], dtype)
        col = {s: i for i, s in enumerate(stations)}
        n_s = len(self.stations)
        self.probe_specs, self.probe_sample = list(probe_specs), probe_sample
        probe_col = {c: 2 * n_s + 2 + i for i, c in enumerate(probes_mod.columns(self.probe_specs))}
        for q in obs.quantity:
            if q.startswith(PROBE) and q[len(PROBE):] not in probe_col:
                raise CaseError(f"quantity {q!r}: no probe {q[len(PROBE):]!r} in the case "
                                f"(its probes: {', '.join(probe_col) or 'none'})")
        # column of each observation in the per-frame observable vector
        # [sediment_height(S), free_surface(S), water_front, sediment_front, probes(C)]
        self.column = np.array([
            col[float(x)] if q == "sediment_height" else n_s + col[float(x)] if q == "free_surface"
            else 2 * n_s if q == "water_front" else 2 * n_s + 1 if q == "sediment_front"
            else probe_col[q[len(PROBE):]]
            for q, x in zip(obs.quantity, obs.x)])
        phase = particles.phase[:nf]
        self.sed = jnp.asarray(phase == Phase.SEDIMENT)
        self.water = jnp.asarray(phase == Phase.WATER)
        self.has_water = bool(np.any(phase == Phase.WATER))
        self.has_sediment = bool(np.any(phase == Phase.SEDIMENT))
        self.fluid = jnp.ones(nf, bool)
        self.mass = jnp.asarray(particles.mass[:nf], dtype)
        self.b = 2.0 * scene.h

    def allocate(self, capacity_multiplier: float):
        """(Re)allocate the neighbour lists (the forward's and the differentiated programs'):
        the case's capacity times capacity_multiplier."""
        self.nbrs0 = self.search.allocate(self.state0.position)
        extra = int(math.ceil(self.nbrs0.idx.shape[1] * (capacity_multiplier - 1.0)))
        if extra:
            self.nbrs0 = self.search.allocate(self.state0.position, extra_capacity=extra)
        self.nbrs0_ad = self.search_ad.with_sublists(self.nbrs0, extra)
        self.capacity = int(self.nbrs0.idx.shape[1])

    def grow_sublists(self):
        """Twice the rows of the lists' sub-lists and 4 more slots, K kept (their own overflow)."""
        if self.nbrs0.wall_idx is not None:  # (a list without them did not run out)
            self.nbrs0 = self.search.grow_sublists(self.nbrs0)
        if self.nbrs0_ad.wall_idx is not None:
            self.nbrs0_ad = self.search_ad.grow_sublists(self.nbrs0_ad)

    def observables(self, state, params):
        nf, dp = self.scene.n_fluid, self.scene.dp
        pos = state.position[:nf]
        vol = self.mass / state.density[:nf]
        sed_h = observe.sediment_height(pos, vol, self.sed, self.stations, self.b)
        fs_h = observe.free_surface_height(pos, vol, self.fluid, self.stations, self.b)
        wf = observe.front(pos, dp, self.water) if self.has_water else jnp.zeros((), pos.dtype)
        sf = observe.front(pos, dp, self.sed) if self.has_sediment else jnp.zeros((), pos.dtype)
        probe = ([probes_mod.flat(self.probe_sample(state, params), self.probe_specs)]
                 if self.probe_specs else [])
        return jnp.concatenate([sed_h, fs_h, wf[None], sf[None], *probe])

    def forward(self, params, *, step=None, tangent: bool = False):
        """tangent: a forward-mode program pushes tangents through this (its list nbrs0_ad)."""
        step = step or self.step
        nbrs0 = self.nbrs0_ad if tangent else self.nbrs0

        def frame(carry, k):
            st, nb = carry
            if self.window_frames:
                cut = (k % self.window_frames) == 0
                st = jax.tree.map(lambda a: jnp.where(cut, jax.lax.stop_gradient(a), a), st)
            (st, nb, rep), _ = rollout.scan_steps(step, st, params, nb,
                                                  self.scene.steps_per_frame, checkpoint=True)
            return (st, nb), (self.observables(st, params),
                              (rep["first_bad_step"], rep["first_bad"], rep["bad_at"]))

        # Verlet: the rates at t = 0 (nbrs0 is always allocated at state0: `allocate`)
        state0 = step.prime(self.state0, params, nbrs0, fresh=True)
        (st, nb), (series, (bad_step, bad_particle, bad_at)) = jax.lax.scan(
            frame, (state0, nbrs0), jnp.arange(self.n_frames))
        series = jnp.concatenate([self.observables(self.state0, params)[None], series])  # (F+1, C)
        col = jnp.asarray(self.column)
        pred = (1 - self.a1) * series[self.k0, col] + self.a1 * series[self.k0 + 1, col]
        bad = bad_step >= 0
        k = jnp.argmax(bad)  # the first frame with a bad step: where, for the message
        first_bad = dict(frame=k, step=bad_step[k], particle=bad_particle[k],
                         at=jax.lax.stop_gradient(bad_at[k]))
        return pred, dict(overflow=nb.did_buffer_overflow, unstable=jnp.any(bad),
                          first_bad=first_bad)
