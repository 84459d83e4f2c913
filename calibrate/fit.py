"""Fit driver: chosen Params fields (log-space, bounded) fitted to observations by
Levenberg-Marquardt (residual Jacobian by jax.jacfwd or central differences) or Adam
(jax.value_and_grad), with the Gauss-Newton covariance at the optimum and a loss landscape.

Parameters are fitted in log-space, z = log p, and every step is projected back into the box
[log lo, log hi] (default bounds [p0 / 100, 100 p0]). (A sigmoid map onto the box was tried
first: a fit that touches a bound stays there, because the map's derivative vanishes; measured
on the twin experiment, mu_B stuck at its lower bound from 1/3 of the truth.) Residuals: `eq26` r_i = w_i (pred_i - obs_i) / |obs_i|
(the reported error is sqrt(mean r^2), eq. 26 for unit weights), `lsq` r_i = w_i (pred_i - obs_i).
"""
from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import case
from sphjax.case import CaseError
from sphjax.ensemble import PARAM_KEYS
from sphjax.probes import make_probes

from . import optim
from .model import ForwardModel


FD_STEP = 0.05  # log-space step of the finite-difference Jacobian (5 %)
MAX_REJECTED = 5  # LM stops after this many rejected trial steps in a row (damping x 2^15)
# |d r_i / d log p| above this is no physical sensitivity (residuals are relative, O(1)): the
# derivative of the rollout has blown up (measured: 1.8e17 for the Birnbaum HBP fit at dp 0.0084,
# where central differences give entries of order 1)
MAX_SENSITIVITY = 1e6


class FitError(RuntimeError):
    """A fit could not go on (overflow, instability): the message says what to change."""


class Fit:
    def __init__(self, cfg, obs, names, *, loss="eq26", bounds=None, window=None,
                 capacity_multiplier=None):
        allowed = ", ".join(k for k in PARAM_KEYS if k != "c0")
        if not names:
            raise CaseError(f"--params: expected one or more of {allowed}")
        for n in names:
            if n not in PARAM_KEYS or n == "c0":
                raise CaseError(f"--params {n}: not a calibratable Params key; allowed: {allowed}")
        if loss not in ("eq26", "lsq"):
            raise CaseError(f"--loss {loss!r}: expected 'eq26' or 'lsq'")
        self.cfg, self.obs, self.names, self.loss_kind = cfg, obs, list(names), loss
        self.scene, self.particles, self.params = case.build(cfg)
        self.fields = [PARAM_KEYS[n] for n in names]
        dtype = jnp.dtype(self.scene.precision)
        p0 = np.array([float(getattr(self.params, f)) for f in self.fields])
        for n, v in zip(self.names, p0):
            if not v > 0:
                raise CaseError(f"--params {n}: its case value {v:g} must be > 0 for a log-space "
                                f"fit (start it with --set {n}=...)")
        # bounds: [[lo, hi]] per name, or {name: [lo, hi]} for some (the rest [p0 / 100, 100 p0])
        default = {n: [v / 100, v * 100] for n, v in zip(self.names, p0)}
        if isinstance(bounds, dict):
            bounds = [bounds.get(n, default[n]) for n in self.names]
        b = np.array(bounds if bounds is not None else [default[n] for n in self.names], float)
        self.lo, self.hi = jnp.asarray(np.log(b[:, 0]), dtype), jnp.asarray(np.log(b[:, 1]), dtype)
        # the neighbour list is allocated once for the whole fit: generous headroom
        if capacity_multiplier is None:
            capacity_multiplier = max(2.0, cfg["neighbors.capacity_multiplier"])
        self.model = ForwardModel(self.scene, self.particles, obs, window=window,
                                  capacity_multiplier=capacity_multiplier,
                                  probe_specs=cfg["probes"],
                                  probe_sample=make_probes(cfg, self.particles))
        self.obs_v = jnp.asarray(obs.value, dtype)
        scale = np.abs(obs.value) if loss == "eq26" else np.ones(len(obs))
        self.rw = jnp.asarray(obs.weight / np.where(scale > 0, scale, 1.0), dtype)
        self.traces = 0  # incremented when the residual function is (re)traced
        self._vg = jax.jit(jax.value_and_grad(self._cost_aux, has_aux=True))
        self._jac = jax.jit(jax.jacfwd(self._residuals_with_r, has_aux=True))
        self._res = jax.jit(self._residuals)
        self._cost = jax.jit(lambda z: self._cost_aux(z)[0])

    # parameter transform -------------------------------------------------------------
    def to_params(self, z):
        return jnp.exp(z)

    def project(self, z):
        """z clipped into the bounds' box (log-space)."""
        return jnp.clip(z, self.lo, self.hi)

    def to_z(self, p):
        return self.project(jnp.log(jnp.asarray(p, self.lo.dtype)))

    def _residuals(self, z):
        self.traces += 1
        p = self.to_params(z)
        params = self.params.replace(**{f: p[i] for i, f in enumerate(self.fields)})
        pred, aux = self.model.forward(params)
        return self.rw * (pred - self.obs_v), (pred, aux)

    def _residuals_with_r(self, z):
        r, aux = self._residuals(z)
        return r, (r, aux)

    def _cost_aux(self, z):
        r, aux = self._residuals(z)
        return 0.5 * jnp.sum(r * r), aux

    def error(self, r) -> float:
        """eq. 26 (for loss='eq26') or the RMS residual."""
        return float(jnp.sqrt(jnp.mean(r * r)))

    @staticmethod
    def _check(aux, what):
        if bool(aux["overflow"]):
            raise FitError(f"neighbour list overflowed during the {what}: raise the fit's "
                           f"headroom, --set neighbors.capacity_multiplier=3 (the fit uses at least 2)")
        if bool(aux["unstable"]):
            raise FitError(f"the rollout went unstable during the {what}: narrow the bounds")

    def _check_jacobian(self, J, jacobian):
        a = np.abs(np.asarray(J, float))
        if np.all(np.isfinite(a)) and a.max(initial=0.0) <= MAX_SENSITIVITY:
            return
        worst = [n for n, col in zip(self.names, a.T) if not np.all(np.isfinite(col))
                 or col.max() > MAX_SENSITIVITY]
        size = "not finite" if not np.all(np.isfinite(a)) else f"up to {a.max():.3g}"
        hint = ("the exact derivative of this rollout has blown up: use --jacobian fd, a shorter "
                "--window or a lower sediment.mu_max" if jacobian == "ad" else "narrow the bounds")
        raise FitError(f"the residual Jacobian is unusable (d r / d log p {size} for "
                       f"{', '.join(worst)}): {hint}")

    # the fit ---------------------------------------------------------------------------
    def _jac_fd(self, z, step=FD_STEP, log=print):
        """Central finite-difference Jacobian in log-space (2 k + 1 forward runs): for rollouts
        whose exact derivative is dominated by chaos (measured on the Rondon collapse over 0.7 s:
        d cost / d log tau_B = +171 by jacfwd, -103 by a 1 % difference, -72 by 10 %), a
        difference over a finite step follows the cost's trend instead of its roughness."""
        t0 = time.perf_counter()
        r, aux = self._res(z)
        cols = []
        for k in range(z.shape[0]):
            e = jnp.zeros_like(z).at[k].set(step)
            (r_hi, (_, a_hi)), (r_lo, (_, a_lo)) = self._res(z + e), self._res(z - e)
            self._check(a_hi, "finite-difference Jacobian")
            self._check(a_lo, "finite-difference Jacobian")
            cols.append((r_hi - r_lo) / (2 * step))
            log(f"  finite-difference Jacobian: {self.names[k]} done, {2 * k + 3}/"
                f"{2 * z.shape[0] + 1} runs, {time.perf_counter() - t0:.0f} s")
        return jnp.stack(cols, axis=1), (r, aux)

    def run(self, *, method="lm", iters=20, p_init=None, lr=0.1, tol=1e-6, log=print,
            jacobian="ad"):
        """jacobian (LM only): "ad" (jax.jacfwd through the rollout) or "fd" (_jac_fd)."""
        z = self.to_z(p_init if p_init is not None else
                      [float(getattr(self.params, f)) for f in self.fields])
        z_start = z
        hist = []
        t0 = time.perf_counter()
        n_grad = n_fwd = 0
        if method == "lm":
            init, update = optim.levenberg_marquardt(project=self.project)
        elif method == "adam":
            init, update = optim.adam(lr=lr, project=self.project)
        else:
            raise CaseError(f"--method {method!r}: expected 'lm' or 'adam'")
        if jacobian not in ("ad", "fd"):
            raise CaseError(f"--jacobian {jacobian!r}: expected 'ad' or 'fd'")
        jac = self._jac if jacobian == "ad" else functools.partial(self._jac_fd, log=log)
        fd_runs = 0 if jacobian == "ad" else 2 * z.shape[0] + 1  # forward runs per Jacobian
        state = init(z)
        J = None  # LM: the Jacobian at z, kept while trial steps are rejected
        rejected = 0
        pred0 = None  # predictions at the start, for the fitted-vs-observed picture
        for it in range(iters):
            if method == "lm":
                if J is None:
                    J, (r, (pred, aux)) = jac(z)
                    self._check(aux, "fit")
                    self._check_jacobian(J, jacobian)
                    n_grad += 1
                grad = J.T @ r
                z_new, state, accepted = update(r, J, state, z, self._cost)
                n_fwd += 1
                if bool(accepted):
                    J = None
            else:
                (cost, (pred, aux)), grad = self._vg(z)
                self._check(aux, "fit")
                n_grad += 1
                r = self.rw * (pred - self.obs_v)
                z_new, state = update(grad, state, z)
                accepted = True
            pred0 = pred if pred0 is None else pred0
            rec = dict(iter=it, error=self.error(r), cost=float(0.5 * r @ r),
                       grad_norm=float(jnp.linalg.norm(grad)),
                       params=[float(v) for v in self.to_params(z)], accepted=bool(accepted))
            hist.append(rec)
            log(f"iter {it:3d}  error {rec['error']:.5g}  |grad| {rec['grad_norm']:.3g}  "
                + "  ".join(f"{n} {v:.5g}" for n, v in zip(self.names, rec["params"])))
            step = float(jnp.max(jnp.abs(z_new - z)))
            z = z_new
            if accepted and step < tol:
                break
            rejected = 0 if accepted else rejected + 1
            if rejected >= MAX_REJECTED:
                break  # no step, however short, lowers the cost: a minimum (to rounding)
        if J is None:  # (LM after a rejected step still holds the Jacobian at z)
            J, (r, (pred, aux)) = jac(z)
            self._check(aux, "fit")
            n_grad += 1
        unc = self.uncertainty(z, r, J)
        return dict(names=self.names, method=method, jacobian=jacobian, loss=self.loss_kind,
                    initial=[float(v) for v in self.to_params(z_start)],
                    fitted=[float(v) for v in self.to_params(z)], error=self.error(r),
                    history=hist, wall_s=time.perf_counter() - t0, gradient_evaluations=n_grad,
                    forward_evaluations=n_fwd + fd_runs * n_grad,
                    predictions=[float(v) for v in pred],
                    initial_predictions=[float(v) for v in (pred if pred0 is None else pred0)],
                    **unc)

    def uncertainty(self, z, r, J):
        """Gauss-Newton covariance sigma^2 (J^T J)^-1 in parameter space (delta method)."""
        p = self.to_params(z)
        dpdz = p
        Jp = J / dpdz[None, :]
        n, k = J.shape
        sigma2 = float(r @ r) / max(n - k, 1)
        try:
            cov = sigma2 * np.linalg.inv(np.asarray(Jp.T @ Jp, float))
        except np.linalg.LinAlgError:
            cov = np.full((k, k), np.nan)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
        corr = cov / np.outer(se, se) if np.all(se > 0) else np.full((k, k), np.nan)
        return dict(standard_errors=se.tolist(), covariance=cov.tolist(),
                    correlation=corr.tolist(), sigma2=sigma2)

    def landscape(self, centre, factor=3.0, n=5, log=print):
        """The error (eq. 26, or the RMS residual for loss='lsq') on an n x n log grid of the
        first two parameters, centre / factor .. centre * factor: one vmapped forward run per
        row of n members, the same compiled function for every row, progress after each.
        Returns dict(values_0, values_1, error[n][n]) as lists: NaN where a member's rollout
        overflowed, went unstable or gave no finite error (each is named in the log)."""
        c = np.asarray(centre, float)
        g0 = np.geomspace(c[0] / factor, c[0] * factor, n)
        g1 = np.geomspace(c[1] / factor, c[1] * factor, n)
        rest = c[2:]

        def err(p0, p1):
            vals = jnp.concatenate([jnp.stack([p0, p1]), jnp.asarray(rest, p0.dtype)])
            r, (_, aux) = self._residuals(jnp.log(vals))
            return jnp.sqrt(jnp.mean(r * r)), aux

        dt = self.lo.dtype
        row = jax.jit(jax.vmap(err, in_axes=(None, 0)))
        e = np.empty((n, n))
        t0 = time.perf_counter()
        for i, p0 in enumerate(g0):
            ei, aux = row(jnp.asarray(p0, dt), jnp.asarray(g1, dt))
            ei = np.asarray(ei, float)
            bad = (np.asarray(aux["overflow"], bool) | np.asarray(aux["unstable"], bool)
                   | ~np.isfinite(ei))
            e[i] = np.where(bad, np.nan, ei)
            for p1 in g1[bad]:
                log(f"landscape: no error at {self.names[0]} = {p0:.4g}, {self.names[1]} = "
                    f"{p1:.4g} (the rollout overflowed its neighbour list or went unstable)")
            done = time.perf_counter() - t0
            log(f"landscape row {i + 1}/{n} ({self.names[0]} = {p0:.4g}): min error "
                f"{np.nanmin(e[i], initial=np.inf):.4g}, {done:.0f} s, "
                f"ETA {done / (i + 1) * (n - i - 1):.0f} s")
        return dict(values_0=g0.tolist(), values_1=g1.tolist(), error=e.tolist())
