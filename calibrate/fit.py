"""Fit driver: chosen Params fields (log-space, bounded) fitted to observations by
Levenberg-Marquardt (residual Jacobian exact, by jax.jacfwd, or by batched forward differences,
or chosen between them as the fit goes: calibrate/jacobian.py; a derivative-free pattern search
where it runs out of steps) or Adam (its gradient by
forward mode up to FORWARD_GRAD_MAX parameters, by reverse mode, jax.value_and_grad, above),
with the Gauss-Newton covariance at the optimum, a global first guess on a vmapped grid
(`global_start`) and a loss landscape (both calibrate/grids.py's). The evaluations it calls
(residuals, Jacobians, gradients, each redone on a neighbour-list overflow) are
calibrate/evaluate.py's. Its loop state can be saved at every iteration and the loop started
from it again (`Fit.run`'s save and resume: calibrate/checkpoint.py).

Parameters are fitted in log-space, z = log p, and every step is projected back into the box
[log lo, log hi] (default bounds [p0 / 100, 100 p0]). (A sigmoid map onto the box was tried
first: a fit that touches a bound stays there, because the map's derivative vanishes; measured
on the twin experiment, mu_B stuck at its lower bound from 1/3 of the truth.)
"""
from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from sphjax.case import CaseError

from . import jacobian as jac_mod, optim
from .evaluate import FORWARD_GRAD_MAX, FitError
from .grids import Grids

__all__ = ["Fit", "FitError", "FORWARD_GRAD_MAX"]

MAX_REJECTED = 5  # LM stops after this many rejected trial steps in a row (damping x 2^15)
FTOL = 1e-2  # LM stops when two accepted steps in a row each lower the cost by less than this
BROYDEN = 4  # accepted steps on rank-1 updates between computed Jacobians
# log-space steps of the pattern search LM falls back on when it runs out of steps (the second
# only if the first finds no lower point): on the chaotic Rondon cost at dp 0.006 the fine stage
# rejected five steps from the coarse optimum (0.368) where a point 13 % lower in both
# parameters scored 0.329
PATTERN_STEPS = (0.2, 0.1)
# the state of Fit.run's loop at the top of an iteration, as `save` gets it and `resume` takes it
# (wall_s: the seconds of fit so far; the rest are the loop's own variables, see Fit.run)
LOOP = ("it", "z", "z_start", "state", "J", "updated", "small", "single", "rejected", "pred0",
        "hist", "patterns", "n_grad", "n_fwd", "n_fd", "mode", "checked_at", "took_all", "wall_s")


def pattern_points(z, step):
    """k + 1 points around z (k parameters) a log-step `step` away along a minimal positive
    spanning set: +e_i for each parameter and -(1, ..., 1) / sqrt(k), so that every descent
    direction is within 90 degrees of one of them (the same batch shape as the forward
    finite-difference stencil: no new program)."""
    z = np.asarray(z, float)
    k = z.shape[0]
    dirs = np.concatenate([np.eye(k), -np.ones((1, k)) / np.sqrt(k)])
    return z[None] + step * dirs


class Fit(Grids):
    """A fit of `names` (Params keys) to `obs`; Fit(cfg, obs, names, ...) as Evaluations."""

    # the fit ---------------------------------------------------------------------------
    def _choose(self, z, log, J_ad=None):
        """--jacobian auto at z: both Jacobians (J_ad: the exact one, when already known),
        compared. The exact one is first taken along the descent direction of the differences
        alone (one tangent: a blown-up or wrong-way derivative costs one pass to detect), and
        in full only when that agrees. Returns (J, (r, (pred, aux)), record)."""
        J_fd, out = self._jac_fd(z, log=log)
        t0 = time.perf_counter()
        if J_ad is None:
            v = -np.asarray(J_fd.T @ out[0], float)
            v = v / np.linalg.norm(v) if np.linalg.norm(v) > 0 else np.ones_like(v) / len(v) ** .5
            _, jv, _ = self._jvp(z, v)
            cmp = jac_mod.compare(np.asarray(jv)[:, None], np.asarray(J_fd @ v)[:, None],
                                  out[0], ["the descent direction"])
            if not cmp["agree"]:
                log(f"  jacobian check ({time.perf_counter() - t0:.0f} s, one tangent): "
                    f"{cmp['reason']} -> finite differences")
                return J_fd, out, dict(used="fd", reason=cmp["reason"], check=cmp["columns"])
            J_ad, _ = self._jac(z)
        cmp = jac_mod.compare(J_ad, J_fd, out[0], self.names)
        used = "ad" if cmp["agree"] else "fd"
        log(f"  jacobian check ({time.perf_counter() - t0:.0f} s for the exact one): "
            f"{cmp['reason']} -> {'exact' if used == 'ad' else 'finite differences'}")
        return (J_ad if used == "ad" else J_fd), out, dict(used=used, reason=cmp["reason"],
                                                          check=cmp["columns"])

    def run(self, *, method="lm", iters=30, p_init=None, lr=0.1, tol=1e-6, ftol=FTOL, log=None,
            jacobian="auto", broyden=BROYDEN, why=None, save=None, resume=None):
        """jacobian (LM only): "ad" (jax.jacfwd through the rollout), "fd" (batched forward
        differences) or "auto": both at the start, the exact one while they agree, re-checked
        whenever LM rejects a step; once they disagree, differences for the rest of the fit.
        broyden: after each computed Jacobian, up to this many accepted steps update it by
        Broyden's rank-1 secant (the trial run's residuals: no extra run) instead of computing it
        anew; a step rejected with an updated Jacobian computes it anew.
        why: the reason recorded for a given "ad" or "fd" (default: the flag).
        Stops on LM's own rules: a step below tol, two accepted steps in a row that lower the
        cost by less than ftol (relative) each, a rejected step (with a computed Jacobian) whose
        model promised less than ftol (`optim.stalled`), MAX_REJECTED rejections in a row (after
        a `pattern_search` that found no lower point: one that does moves LM there, on a new
        Jacobian), or the iteration cap. A trial step whose rollout goes unstable costs inf: it is
        rejected (its record says where it went unstable) and LM goes on with more damping; an
        unstable start, accepted point or Jacobian stops the fit (FitUnstable).
        save(loop): called at the top of every iteration with the loop's state ({name: value}
        for the names of LOOP), e.g. to write a checkpoint (calibrate/checkpoint.py); resume:
        such a state (of a fit with the same arguments and lists grown as `regrow` redoes),
        from which the loop goes on as it would have: the same iterates, to the bit."""
        log = log or self.log
        z = self.to_z(p_init if p_init is not None else
                      [float(getattr(self.params, f)) for f in self.fields])
        z_start = z
        hist = []
        t0 = time.perf_counter()
        n_grad = n_fwd = n_fd = 0
        if method == "lm":
            init, update = optim.levenberg_marquardt(project=self.project)
        elif method == "adam":
            init, update = optim.adam(lr=lr, project=self.project)
        else:
            raise CaseError(f"--method {method!r}: expected 'lm' or 'adam'")
        if jacobian not in ("auto", "ad", "fd"):
            raise CaseError(f"--jacobian {jacobian!r}: expected 'auto', 'ad' or 'fd'")
        mode = None if jacobian == "auto" else jacobian
        checked_at = None  # where auto last compared the two Jacobians
        fd_runs = z.shape[0] + 1  # the forward stencil (calibrate/jacobian.py)

        def jac_at(z, J_ad=None):
            nonlocal mode, n_fd, checked_at
            if mode is None or J_ad is not None:
                J, out, rec = self._choose(z, log, J_ad)
                mode = rec["used"]
                n_fd += 1
                checked_at = np.asarray(z)
            else:
                J, out = self._jac(z) if mode == "ad" else self._jac_fd(z, log=log)
                n_fd += mode == "fd"
                rec = dict(used=mode, reason=(why or f"--jacobian {jacobian}")
                           if jacobian != "auto" else "kept from the last check")
            self._check(out[1][1], "fit", z)
            self._check_jacobian(J, mode)
            return J, out, rec

        state = init(z)
        J = None  # LM: the Jacobian at z, kept while trial steps are rejected
        updated = 0  # Broyden updates since J was last computed (0: J is exact or fd)
        small = 0  # accepted steps in a row that lowered the cost by less than ftol
        single = None  # (r, pred) of a single (unbatched) run at z, once known
        rejected = 0
        pred0 = None  # predictions at the start, for the fitted-vs-observed picture
        stop = f"iteration cap ({iters})"
        took_all = []
        patterns = []  # the pattern searches LM fell back on (pattern_search)
        it0 = 0
        if resume is not None:
            (it0, z, z_start, state, J, updated, small, single, rejected, pred0, hist, patterns,
             n_grad, n_fwd, n_fd, mode, checked_at, took_all, wall) = (resume[k] for k in LOOP)
            t0 -= wall
            if single is not None:   # (LM) the residuals at z, as each iteration leaves them
                r, pred = single
            log(f"resumed at iteration {it0} (of at most {iters}) from " + ", ".join(
                f"{n} = {v:.5g}" for n, v in zip(self.names, np.exp(np.asarray(z, float)))))
        for it in range(it0, iters):
            if save is not None:   # the state this iteration starts from
                save(dict(zip(LOOP, (it, z, z_start, state, J, updated, small, single, rejected,
                                     pred0, hist, patterns, n_grad, n_fwd, n_fd, mode, checked_at,
                                     took_all, time.perf_counter() - t0))))
            t_it = time.perf_counter()
            rec_j = None
            if method == "lm":
                if J is None:
                    J, (r, (pred, aux)), rec_j = jac_at(z)
                    n_grad += 1
                    if single is None:   # LM compares single runs only (see below)
                        r, (pred, aux) = self._res(z)
                        n_fwd += 1
                        single = (r, pred)
                    r, pred = single
                elif (rejected and mode == "ad" and jacobian == "auto" and not updated
                      and not np.array_equal(np.asarray(z), checked_at)):
                    J, (_, (_, aux)), rec_j = jac_at(z, J_ad=J)  # the check, again
                    n_grad += 1
                elif updated:
                    rec_j = dict(used="broyden", reason=f"rank-1 update {updated} of the "
                                 f"{mode} Jacobian by the last step's residuals (no extra run)")
                grad = J.T @ r
                if not np.any(np.asarray(J)):
                    # the residuals do not depend on the parameters here: no step can help
                    stop = ("the Jacobian is zero: the residuals do not respond to the parameters "
                            "here (a plateau, e.g. where the viscosity cap binds everywhere)")
                    hist.append(dict(iter=it, error=self.error(r), cost=float(0.5 * r @ r),
                                     grad_norm=0.0, params=[float(v) for v in self.to_params(z)],
                                     accepted=False, jacobian=rec_j or dict(used=mode, reason="")))
                    pred0 = pred if pred0 is None else pred0
                    break
                computed = not updated   # J computed (exact or differences), not updated
                z_new, state, accepted = update(r, J, state, z, self._cost)
                n_fwd += 1
                unstable = None if bool(accepted) else self._trial_unstable
                if unstable:
                    log(f"  the trial step to {unstable[0]} went unstable ({unstable[1]}): "
                        f"rejected, LM goes on with more damping")
                # the accepted trial's single run is the residual at the new point: a batch's
                # centre run differs from it by float32 reduction order, which on a chaotic
                # rollout moved the Rondon cost by 0.01 and made LM reject sound trials
                single = self._trial if bool(accepted) else (r, pred)
                if bool(accepted) and updated < broyden:
                    # Broyden's update: the secant of the accepted step, J dz = r_new - r
                    dz = z_new - z
                    J = J + jnp.outer(single[0] - r - J @ dz, dz) / (dz @ dz)
                    updated += 1
                elif bool(accepted) or updated:
                    # accepted after the updates' quota, or rejected with an updated J: anew
                    J, updated = None, 0
            else:
                (cost, (pred, aux)), grad = self._vg(z)
                self._check(aux, "fit", z)
                n_grad += 1
                r = self.rw * (pred - self.obs_v)
                z_new, state = update(grad, state, z)
                accepted, unstable = True, None
            pred0 = pred if pred0 is None else pred0
            cost = float(0.5 * r @ r)
            rec = dict(iter=it, error=self.error(r), cost=cost,
                       grad_norm=float(jnp.linalg.norm(grad)),
                       params=[float(v) for v in self.to_params(z)], accepted=bool(accepted),
                       jacobian=(rec_j or dict(used=mode, reason="kept: the Jacobian at this "
                                               "point, after a rejected step"))
                       if method == "lm" else dict(used="ad", reason="adam: " + self.gradient_mode))
            if unstable:
                rec["trial_unstable"] = f"at {unstable[0]}: {unstable[1]}"
            hist.append(rec)
            took = time.perf_counter() - t_it
            took_all.append(took)
            elapsed = time.perf_counter() - t0
            per = float(np.median(took_all[1:] if len(took_all) > 1 else took_all))
            log(f"iter {it:3d}  error {rec['error']:.5g}  |grad| {rec['grad_norm']:.3g}  "
                + "  ".join(f"{n} {v:.5g}" for n, v in zip(self.names, rec["params"]))
                + f"  [{'accepted' if accepted else 'rejected'}, {rec['jacobian']['used']}; "
                f"{took:.0f} s, {elapsed:.0f} s in all; at the median iteration's pace the cap "
                f"is {per * (iters - it - 1) / 60:.1f} min away]")
            step = float(jnp.max(jnp.abs(z_new - z)))
            z = z_new
            if method == "lm":
                r, pred = single
            if accepted and method == "lm":
                new_cost = float(state.cost)
                if step < tol:
                    stop = f"step below {tol:g}"
                    break
                small = small + 1 if cost > 0 and (cost - new_cost) / cost < ftol else 0
                if small >= 2:
                    stop = (f"two accepted steps in a row lowered the cost by less than "
                            f"{100 * ftol:g} % each")
                    break
            elif accepted and step < tol:
                stop = f"step below {tol:g}"
                break
            rejected = 0 if accepted else rejected + 1
            if method == "lm" and not accepted and computed and optim.stalled(state, cost, ftol):
                stop = (f"a rejected step whose model promised less than {100 * ftol:g} % of "
                        f"the cost (a minimum to within {100 * ftol:g} %)")
                break
            if rejected >= MAX_REJECTED:
                # a minimum only where the gradient is small: at a rough cost (a chaotic run's
                # finite differences) LM also runs out of steps far from one, so it looks
                # around first, without derivatives
                z_found, found = self.pattern_search(z, r, log)   # (only LM rejects steps)
                patterns.append(dict(found, iter=it))
                if z_found is not None:   # LM goes on from there, on a new Jacobian
                    z, single = jnp.asarray(z_found, z.dtype), self._trial
                    J, updated, rejected, small, state = None, 0, 0, 0, init(z)
                    continue
                g, g0 = rec["grad_norm"], hist[0]["grad_norm"]
                steps = "/".join(f"{100 * (np.exp(d) - 1):.0f}" for d in PATTERN_STEPS)
                stop = (f"{MAX_REJECTED} rejected steps in a row at |grad| {g:.3g} "
                        f"({100 * g / g0:.0f} % of this stage's first): no step along the "
                        f"Jacobian lowered the cost; a minimum if that is small, else a cost "
                        f"too rough here for its Jacobian" if g0 > 0 else
                        f"{MAX_REJECTED} rejected steps in a row (a minimum, to rounding)")
                stop += f", and no point of a pattern search {steps} % away was lower"
                break
        if J is None or updated:  # the covariance needs a computed Jacobian at z
            J, (r, (pred, aux)), _ = jac_at(z)
            n_grad += 1
        # the reported figure from one single (unbatched) run at the fitted point
        r, (pred, aux) = self._res(z)
        self._check(aux, "final evaluation", z)
        n_fwd += 1
        log(f"stopped: {stop}")
        unc = self.uncertainty(z, r, J)
        return dict(names=self.names, method=method, jacobian=jacobian, loss=self.loss_kind,
                    stop_reason=stop,
                    initial=[float(v) for v in self.to_params(z_start)],
                    fitted=[float(v) for v in self.to_params(z)], error=self.error(r),
                    history=hist, wall_s=time.perf_counter() - t0, gradient_evaluations=n_grad,
                    forward_evaluations=n_fwd + fd_runs * n_fd + sum(  # + the pattern searches'
                        len(t["points"]) + t["single_run"]
                        for p in patterns for t in p["tried"]),
                    neighbour_capacity=self.model.capacity, pattern_searches=patterns,
                    predictions=[float(v) for v in pred],
                    initial_predictions=[float(v) for v in (pred if pred0 is None else pred0)],
                    **unc)

    def pattern_search(self, z, r, log=None, steps=PATTERN_STEPS):
        """A derivative-free look around z (its residuals r, from a single run), for when LM has
        run out of steps: for each log-step of `steps` in turn, the `pattern_points` (projected
        into the box; a point the box puts back on z is left out) as one batched rollout; the
        best of them, if its error is below z's, is run alone (a batch member differs from a
        single run by float32 reduction order) and taken if that single run's error is lower
        (its residuals are then `self._trial`). Both errors of that comparison come from single
        runs' residuals summed the same way, so rounding cannot take a point for a better one.
        Returns (the point taken, or None; dict(moved, params (where it ended: z if not moved),
        tried=[dict(step, points, errors, single_run, single_error)])): errors NaN where a
        member went unstable or is z itself, single_error None without a single run or where it
        went unstable."""
        log = log or self.log
        z = np.asarray(z, float)
        error = self.error(r)
        tried = []
        for step in steps:
            t0 = time.perf_counter()
            zs = np.clip(pattern_points(z, step), np.asarray(self.lo, float)[None],
                         np.asarray(self.hi, float)[None])
            errs = self._errors(zs)
            errs[np.all(np.isclose(zs, z[None], rtol=0, atol=1e-6), axis=1)] = np.nan  # z again
            i = int(np.nanargmin(errs)) if np.any(np.isfinite(errs)) else None
            rec = dict(step=step, points=np.exp(zs).tolist(), errors=errs.tolist(),
                       single_run=False, single_error=None)
            tried.append(rec)
            moved = False
            if i is not None and errs[i] < error:
                rec["single_run"] = True
                if np.isfinite(float(self._cost(zs[i]))):   # inf: the run went unstable
                    rec["single_error"] = self.error(self._trial[0])
                    moved = rec["single_error"] < error
            log(f"  pattern search {100 * (np.exp(step) - 1):.0f} % around the point (error "
                f"{error:.5g}, {len(zs)} runs in one batch and "
                f"{'one' if rec['single_run'] else 'no'} single run, "
                f"{time.perf_counter() - t0:.0f} s): best "
                + (f"{errs[i]:.5g}" if i is not None else "none (all unstable or z itself)")
                + (f" (alone {rec['single_error']:.5g})" if rec["single_error"] is not None
                   else " (alone: unstable)" if rec["single_run"] else "")
                + (" -> moved there, LM goes on" if moved else ""))
            if moved:
                return zs[i], dict(moved=True, params=np.exp(zs[i]).tolist(), tried=tried)
        return None, dict(moved=False, params=np.exp(z).tolist(), tried=tried)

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
