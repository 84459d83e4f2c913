"""The evaluations a fit is made of: the chosen Params fields in log-space within their bounds,
the residuals of the differentiable rollout (calibrate/model.py) against the observations, and
their compiled forms (one run, a batched run, the exact Jacobian, one tangent, Adam's
value_and_grad, a finite-difference Jacobian), each of which grows the neighbour list and redoes
itself when its rollout overflowed. `Fit` (calibrate/fit.py) drives them.

Residuals: `eq26` r_i = w_i (pred_i - obs_i) / |obs_i| (the reported error is sqrt(mean r^2),
eq. 26 for unit weights), `lsq` r_i = w_i (pred_i - obs_i).
"""
from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import case, neighbors
from sphjax.case import CaseError
from sphjax.ensemble import MEMBERS, PARAM_KEYS
from sphjax.probes import make_probes
from sphjax.rollout import describe_bad

from . import jacobian as jac_mod
from .model import ForwardModel
from .spread import over_devices

GROW, GROW_ATTEMPTS = 1.25, 3  # neighbour capacity growth on an overflow, and how often
# Adam's gradient by forward mode up to this many parameters, by reverse mode above: on the lab
# case (dp 0.02, 0.2 s, 2-core CPU) value_and_grad cost 6.5 forward runs by reverse mode
# (checkpointed), 4.1 by forward mode with two tangents (BENCHMARKS.md "Gradient cost"; 11 and
# 3.5 since, the tangents spread over two CPU devices); a tangent costs ~1.5 forward runs, so
# forward mode stays ahead up to three parameters.
FORWARD_GRAD_MAX = 3
# the sediment Params each law reads (sphjax/physics/rheology.py); every law is capped at mu_max
LAW_KEYS = {"newtonian": ("sediment.mu_B",),
            "bingham": ("sediment.mu_B", "sediment.tau_B"),
            "cross": ("sediment.mu_B", "sediment.mu_0", "sediment.cross_K", "sediment.cross_m"),
            "bingham_cross": ("sediment.mu_B", "sediment.tau_B"),
            "hbp": ("sediment.K", "sediment.n", "sediment.m_reg", "sediment.tau_B")}
# Params keys read only while a physics switch is on: key -> (switch, its value when off)
SWITCHED_BY = {"physics.delta": ("physics.density_diffusion", "none"),
               "eps_xsph": ("physics.xsph", False),
               "alpha": ("physics.artificial_viscosity", False),
               "beta": ("physics.artificial_viscosity", False),
               "water.mu": ("physics.laminar_viscosity", False)}


def _on_one_device(a):
    """a, a result of a program over several devices, moved to the first (Evaluations._call)."""
    return jax.device_put(a, jax.local_devices()[0]) if isinstance(a, jax.Array) else a


class FitError(RuntimeError):
    """A fit could not go on (overflow, instability): the message says what to change."""


class FitUnstable(FitError):
    """A fit's rollout went unstable: the message names the step, time and particle (exit 3,
    as a run that stops)."""


class Evaluations:
    """A fit's parameters, residuals and compiled evaluations (see the module's docstring)."""

    grown = ()   # (a tuple: `_grow` replaces it, so this default is never shared)

    def __init__(self, cfg, obs, names, *, loss="eq26", bounds=None, window=None,
                 capacity_multiplier=None, log=print):
        self.check_names(names)
        self.check_in_case(cfg, names)
        if loss not in ("eq26", "lsq"):
            raise CaseError(f"--loss {loss!r}: expected 'eq26' or 'lsq'")
        if loss == "eq26" and np.any(obs.value == 0):
            raise CaseError(f"--loss eq26 divides by the observed values, and "
                            f"{int(np.sum(obs.value == 0))} of them are 0: use --loss lsq")
        self.cfg, self.obs, self.names, self.loss_kind = cfg, obs, list(names), loss
        self.scene, self.particles, self.params = case.build(cfg)
        self.fields = [PARAM_KEYS[n] for n in names]
        dtype = jnp.dtype(self.scene.precision)
        p0 = np.array([float(getattr(self.params, f)) for f in self.fields])
        self.check_start(self.names, p0)
        # bounds: [[lo, hi]] per name, or {name: [lo, hi]} for some (the rest [p0 / 100, 100 p0])
        default = {n: [v / 100, v * 100] for n, v in zip(self.names, p0)}
        if isinstance(bounds, dict):
            bounds = [bounds.get(n, default[n]) for n in self.names]
        b = np.array(bounds if bounds is not None else [default[n] for n in self.names], float)
        self.lo, self.hi = jnp.asarray(np.log(b[:, 0]), dtype), jnp.asarray(np.log(b[:, 1]), dtype)
        # the case's neighbour capacity (times capacity_multiplier), grown on an overflow
        self.log = log
        self.capacity_multiplier = capacity_multiplier or 1.0
        self.model = ForwardModel(self.scene, self.particles, obs, window=window,
                                  capacity_multiplier=self.capacity_multiplier,
                                  probe_specs=cfg["probes"],
                                  probe_sample=make_probes(cfg, self.particles))
        self.obs_v = jnp.asarray(obs.value, dtype)
        scale = np.abs(obs.value) if loss == "eq26" else np.ones(len(obs))
        self.rw = jnp.asarray(obs.weight / scale, dtype)
        # the values and weights enter every program as an argument, not a constant: a fit to
        # other data at the same times reads its compiled programs back (sphjax.compile_cache)
        self.data = (np.asarray(self.obs_v), np.asarray(self.rw))
        self.traces = 0  # incremented when the residual function is (re)traced
        self.grown = ()  # the neighbour lists' growth so far ("slots" or "sublists"), in order
        self._compile()

    @staticmethod
    def check_names(names):
        allowed = ", ".join(k for k in PARAM_KEYS if k != "c0")
        if not names:
            raise CaseError(f"--params: expected one or more of {allowed}")
        for i, n in enumerate(names):
            if n not in PARAM_KEYS or n == "c0":
                raise CaseError(f"--params {n}: not a calibratable Params key; allowed: {allowed}")
            if n in names[:i]:
                raise CaseError(f"--params {','.join(names)}: {n} is given twice; fit each "
                                f"parameter once")

    @staticmethod
    def check_in_case(cfg, names):
        """Each name a parameter the case uses: one it lacks (gate.speed without a gate) or
        never reads (a sediment law's parameter without sediment) would fit a flat cost."""
        for n in names:
            why = Evaluations.unused_because(cfg, n)
            if why:
                raise CaseError(f"--params {n}: has no effect on the case {cfg['name']!r}: "
                                f"{why}; fit a parameter it uses")

    @staticmethod
    def unused_because(cfg, name) -> str | None:
        """Why the case never reads Params key `name` (None: it does)."""
        if name == "gate.speed" and not cfg["gate"]:
            return "it has no [gate]"
        if name.startswith("sediment."):
            law = cfg["sediment.law"]
            if not cfg["has_sediment"]:
                return "it has no sediment block"
            if not cfg["physics.laminar_viscosity"]:
                return "physics.laminar_viscosity = false (no rheology is computed)"
            if name != "sediment.mu_max" and name not in LAW_KEYS[law]:
                return (f"sediment.law = {law!r} reads "
                        f"{', '.join(LAW_KEYS[law] + ('sediment.mu_max',))}")
        switch, off = SWITCHED_BY.get(name, (None, None))
        if switch and cfg[switch] == off:
            return f"{switch} = {'false' if off is False else repr(off)}"
        return None

    @staticmethod
    def check_start(names, values):
        for n, v in zip(names, values):
            if not v > 0:
                raise CaseError(f"--params {n}: its case value {v:g} must be > 0 for a log-space "
                                f"fit (start it with --set {n}=...)")

    # parameter transform -------------------------------------------------------------
    def to_params(self, z):
        return jnp.exp(z)

    def project(self, z):
        """z clipped into the bounds' box (log-space)."""
        return jnp.clip(z, self.lo, self.hi)

    def to_z(self, p):
        return self.project(jnp.log(jnp.asarray(p, self.lo.dtype)))

    def _residuals(self, z, data, step=None, tangent=False):
        """data: (observed values, residual weights), `self.data`. tangent: for a forward-mode
        program (jvp, jacfwd: the model's list for those)."""
        self.traces += 1
        p = self.to_params(z)
        params = self.params.replace(**{f: p[i] for i, f in enumerate(self.fields)})
        pred, aux = self.model.forward(params, step=step, tangent=tangent)
        value, weight = data
        return weight * (pred - value), (pred, aux)

    def _residuals_batch(self, zs, data):
        """_residuals over the rows of zs in one vmapped rollout, whose members rebuild their
        neighbour lists together (one lax.cond for the batch, as in sphjax.ensemble). (Its
        members in turn, `jax.lax.map`, measured the same on the CPU: BENCHMARKS "Batched
        runs".)"""
        one = lambda z, data: self._residuals(z, data, step=self.model.step_batched)  # noqa: E731
        return over_devices(jax.vmap(one, in_axes=(0, None), axis_name=MEMBERS))(zs, data)

    def _residuals_with_r(self, z, data):
        r, aux = self._residuals(z, data, tangent=True)
        return r, (r, aux)

    def _cost_aux(self, z, data, tangent=False):
        r, aux = self._residuals(z, data, tangent=tangent)
        return 0.5 * jnp.sum(r * r), aux

    def error(self, r) -> float:
        """eq. 26 (for loss='eq26') or the RMS residual."""
        return float(jnp.sqrt(jnp.mean(r * r)))

    def _check(self, aux, what, z):
        """FitUnstable if the evaluation at z ((k,), or a batch (B, k) with aux batched) went
        unstable: its parameters, and the step, time and particle of the first bad step."""
        where = self.unstable_at(aux, z)
        if where:
            raise FitUnstable(f"the rollout at {where[0]} went unstable during the {what}: "
                              f"{where[1]}; if the fit stepped there, narrow its --bounds")

    def unstable_at(self, aux, z):
        """None if the evaluation at z (as `_check`'s) stayed stable, else (its parameters, the
        step, time and particle of its first bad step), as text."""
        unstable = np.asarray(aux["unstable"])
        if not unstable.any():
            return None
        m = int(np.argmax(unstable.ravel()))  # the first member that went unstable
        pick = (lambda a: np.asarray(a)[m]) if unstable.ndim else np.asarray
        bad = {k: pick(a) for k, a in aux["first_bad"].items()}
        step_no = int(bad["frame"]) * self.scene.steps_per_frame + int(bad["step"]) + 1
        where = describe_bad(self.scene, self.particles, int(bad["particle"]), step_no,
                             step_no * self.scene.dt, bad["at"])
        p = np.exp(np.asarray(z, float).reshape(-1, len(self.names))[m])
        return ", ".join(f"{n} = {v:.4g}" for n, v in zip(self.names, p)), where

    # evaluations: each grows the neighbour list and redoes itself on an overflow ------------
    def _compile(self):
        self._res_fn = jax.jit(self._residuals)
        self._res_batch_fn = jax.jit(self._residuals_batch)
        self._jac_ad_fn = jax.jit(self._jacobian_forward)
        tangent = functools.partial(self._residuals, tangent=True)
        self._jvp_fn = jax.jit(lambda z, v, data: jax.jvp(lambda z: tangent(z, data), (z,), (v,),
                                                          has_aux=True))
        self._vg_fn = jax.jit(self._value_and_grad_forward if self._forward_grad
                              else self._value_and_grad_reverse)

    @property
    def _forward_grad(self) -> bool:
        """Adam's gradient by forward mode (FORWARD_GRAD_MAX)."""
        return len(self.fields) <= FORWARD_GRAD_MAX

    @property
    def gradient_mode(self) -> str:
        """How Adam's gradient is computed, for the fit's record."""
        return ("forward mode (jax.jvp, one tangent per parameter)" if self._forward_grad
                else "reverse mode (jax.value_and_grad)")

    def _tangents(self, f, z, data):
        """(f(z, data), (k, ...) its derivative in z along each of z's k axes, aux) by forward
        mode: one tangent per parameter, vmapped through one rollout (no checkpoint, no per-step
        memory), the tangents spread over the devices (calibrate/spread.py)."""
        basis = jnp.eye(z.shape[0], dtype=z.dtype)
        along = lambda basis, z, data: jax.vmap(  # noqa: E731
            lambda v: jax.jvp(lambda z: f(z, data), (z,), (v,), has_aux=True))(basis)
        y, dy, aux = over_devices(along)(basis, z, data)
        first = lambda a: a[0]  # noqa: E731  (every tangent's primal is the same)
        return first(y), dy, jax.tree.map(first, aux)

    def _value_and_grad_forward(self, z, data):
        """((cost, aux), grad) as jax.value_and_grad gives it, by forward mode (`_tangents`)."""
        cost, dcost, aux = self._tangents(functools.partial(self._cost_aux, tangent=True), z,
                                          data)
        return (cost, aux), dcost

    def _jacobian_forward(self, z, data):
        """(J, (r, (pred, aux))) as jax.jacfwd(_residuals_with_r, has_aux=True) gives it, the
        tangents spread over the devices (`_tangents`)."""
        _, dr, aux = self._tangents(self._residuals_with_r, z, data)
        return dr.T, aux

    def _value_and_grad_reverse(self, z, data):
        """((cost, aux), grad) by jax.value_and_grad (reverse mode, checkpointed steps), on the
        forward's list: the sub-lists' indices would be saved at every step (0.16 -> 0.23 MB per
        step) for a time within the noise (0.80-0.98)."""
        return jax.value_and_grad(self._cost_aux, has_aux=True)(z, data)

    def _call(self, fn, aux_of, *args):
        # in from the host, out on one device: a program spread over several devices
        # (over_devices) refuses inputs committed to one, and its outputs, on all of them, would
        # make the next single-device program compile again for all of them and run on each
        args = tuple(np.asarray(a) for a in args) + (self.data,)
        for attempt in range(GROW_ATTEMPTS + 1):
            out = jax.tree.map(_on_one_device, getattr(self, fn)(*args))
            if not bool(np.any(np.asarray(aux_of(out)["overflow"]))):
                return out
            if attempt == GROW_ATTEMPTS:
                raise FitError(f"neighbour list still overflows at {self.model.capacity} slots: "
                               f"--set neighbors.capacity_multiplier=3")
            old = self.model.capacity
            if neighbors.sublists_only(aux_of(out)["overflow"]):
                self._grow("sublists")   # the wall rows ran out, not the slots: K stays
                self.log(f"  the list's wall sub-lists ran out: grown to "
                         f"{neighbors.describe(self.model.nbrs0)}, evaluation redone (compiles "
                         f"again)")
            else:
                self._grow("slots")
                self.log(f"  neighbour list overflowed: {old} -> {self.model.capacity} slots per "
                         f"particle, evaluation redone (compiles again)")
            self._compile()

    def _grow(self, kind):
        """One growth of the neighbour lists: "slots" (K x GROW) or "sublists" (their rows)."""
        if kind == "sublists":
            self.model.grow_sublists()
        else:
            self.capacity_multiplier *= GROW
            self.model.allocate(self.capacity_multiplier)
        self.grown += (kind,)

    def regrow(self, grown):
        """The growth of an interrupted fit's lists (`grown`), redone before it resumes: the
        same lists give the same programs, so the same sums (a list grown anew, on the first
        overflow after the resume, would not be the same at the iterates before it)."""
        for kind in grown:
            self._grow(kind)
        if grown:
            self._compile()

    def _res(self, z):
        """(r, (pred, aux)) at z: one forward run."""
        return self._call("_res_fn", lambda o: o[1][1], z)

    def _res_batch(self, zs):
        """(r (B, n), (pred, aux)) at the rows of zs: one batched rollout."""
        return self._call("_res_batch_fn", lambda o: o[1][1], jnp.asarray(zs, self.lo.dtype))

    def _jac(self, z):
        """(J, (r, (pred, aux))): the exact Jacobian by forward mode (`_jacobian_forward`)."""
        return self._call("_jac_ad_fn", lambda o: o[1][1][1], z)

    def _vg(self, z):
        return self._call("_vg_fn", lambda o: o[0][1][1], z)

    def _cost(self, z):
        """0.5 |r|^2 at a trial point; inf where the rollout went unstable (a flagged evaluation,
        which LM rejects)."""
        r, (pred, aux) = self._res(z)
        self._trial = (r, pred)   # the residual at the new point, once LM accepts it
        self._trial_unstable = self.unstable_at(aux, z)   # (its log line, when LM rejects it)
        return jnp.where(jnp.asarray(aux["unstable"]), jnp.inf, 0.5 * jnp.sum(r * r))

    def _jvp(self, z, v):
        """(r, J v, (pred, aux)): the exact derivative along one direction v (one tangent)."""
        return self._call("_jvp_fn", lambda o: o[2][1], z, jnp.asarray(v, self.lo.dtype))

    def _jac_fd(self, z, step=jac_mod.FD_STEP, log=None, central=False):
        """Finite-difference Jacobian in log-space (forward: k + 1 runs; central: 2k + 1), the
        runs as one batched rollout. Returns (J, (r, (pred, aux))) at z, as _jac does."""
        t0 = time.perf_counter()
        zs = jac_mod.stencil(np.asarray(z, float), step, central)
        rb, (pb, aux) = self._res_batch(zs)
        self._check(aux, "finite-difference Jacobian", zs)
        r, J = jac_mod.from_stencil(rb, step, central)
        (log or self.log)(f"  finite-difference Jacobian: {len(zs)} runs in one batch, "
                          f"{time.perf_counter() - t0:.0f} s")
        one = lambda a: a[0]  # noqa: E731
        return (jnp.asarray(J, self.lo.dtype),
                (jnp.asarray(r, self.lo.dtype), (pb[0], jax.tree.map(one, aux))))

    def _check_jacobian(self, J, jacobian):
        if jac_mod.usable(J):
            return
        a = np.abs(np.asarray(J, float))
        worst = [n for n, col in zip(self.names, a.T) if not np.all(np.isfinite(col))
                 or col.max() > jac_mod.MAX_SENSITIVITY]
        size = "not finite" if not np.all(np.isfinite(a)) else f"up to {a.max():.3g}"
        hint = ("the exact derivative of this rollout has blown up: use --jacobian auto or fd, "
                "a shorter --window or a lower sediment.mu_max" if jacobian == "ad"
                else "narrow the bounds")
        raise FitError(f"the residual Jacobian is unusable (d r / d log p {size} for "
                       f"{', '.join(worst)}): {hint}")

    def _errors(self, zs):
        """The error (sqrt mean r^2) of each row of zs from one batched rollout; NaN where the
        member went unstable or gave no finite error."""
        rb, (_, aux) = self._res_batch(zs)
        e = np.sqrt(np.mean(np.asarray(rb, float) ** 2, axis=1))
        return np.where(np.asarray(aux["unstable"], bool) | ~np.isfinite(e), np.nan, e)
