"""The fit's grids of batched rollouts over its parameters: the global first guess over the
log-bounds (`global_start`) and the loss landscape around the fitted values (`landscape`), each
a sequence of vmapped forward runs (calibrate/evaluate.py's `_errors`) with its progress in the
log. `Fit` (calibrate/fit.py) has them as methods."""
from __future__ import annotations

import time

import numpy as np

from .evaluate import Evaluations, FitError


class Grids(Evaluations):
    """global_start and landscape, on Evaluations."""

    # the first guess -----------------------------------------------------------------------
    def global_start(self, n=None, batch=8, log=None):
        """The best point of a coarse grid over the log-bounds: n points per parameter at the
        centres of n equal log-cells (n = 4 for up to two parameters, 3 for three, 2 beyond),
        evaluated as batched rollouts of `batch` members. Returns dict(best, error, points,
        errors) (NaN where a member went unstable)."""
        log = log or self.log
        k = len(self.names)
        n = n or {1: 6, 2: 4, 3: 3}.get(k, 2)
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        axes = [lo[i] + (hi[i] - lo[i]) * (np.arange(n) + 0.5) / n for i in range(k)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, k)
        errs = np.full(len(pts), np.nan)
        t0 = time.perf_counter()
        for s in range(0, len(pts), batch):
            zs = pts[s:s + batch]
            zs_full = np.concatenate([zs, np.repeat(zs[-1:], batch - len(zs), 0)])  # one shape
            errs[s:s + len(zs)] = self._errors(zs_full)[:len(zs)]
            done = time.perf_counter() - t0
            left = done / (s + len(zs)) * (len(pts) - s - len(zs))
            log(f"global start: {s + len(zs)}/{len(pts)} grid points, best error "
                f"{np.nanmin(errs, initial=np.inf):.4g}, {done:.0f} s, ETA {left:.0f} s")
        if not np.any(np.isfinite(errs)):
            raise FitError("global start: every grid point went unstable: narrow the bounds")
        i = int(np.nanargmin(errs))
        best = np.exp(pts[i])
        log("global start: best grid point " + ", ".join(
            f"{nm} = {v:.4g}" for nm, v in zip(self.names, best)) + f" (error {errs[i]:.4g})")
        return dict(best=best.tolist(), error=float(errs[i]), points=np.exp(pts).tolist(),
                    errors=errs.tolist(), wall_s=time.perf_counter() - t0)

    # the landscape -------------------------------------------------------------------------
    def landscape(self, centre, factor=3.0, n=5, log=print):
        """The error (eq. 26, or the RMS residual for loss='lsq') on an n x n log grid of the
        first two parameters, centre / factor .. centre * factor: one vmapped forward run per
        row of n members (the fit's batched rollout, so a row shares the compiled program of the
        finite-difference Jacobians when n = k + 1), progress after each.
        Returns dict(values_0, values_1, error[n][n]) as lists: NaN where a member's rollout
        went unstable or gave no finite error (each is named in the log)."""
        c = np.asarray(centre, float)
        g0 = np.geomspace(c[0] / factor, c[0] * factor, n)
        g1 = np.geomspace(c[1] / factor, c[1] * factor, n)
        e = np.empty((n, n))
        t0 = time.perf_counter()
        for i, p0 in enumerate(g0):
            zs = np.log(np.array([[p0, p1, *c[2:]] for p1 in g1]))
            e[i] = self._errors(zs)
            for p1 in g1[np.isnan(e[i])]:
                log(f"landscape: no error at {self.names[0]} = {p0:.4g}, {self.names[1]} = "
                    f"{p1:.4g} (the rollout went unstable)")
            done = time.perf_counter() - t0
            log(f"landscape row {i + 1}/{n} ({self.names[0]} = {p0:.4g}): min error "
                f"{np.nanmin(e[i], initial=np.inf):.4g}, {done:.0f} s, "
                f"ETA {done / (i + 1) * (n - i - 1):.0f} s")
        return dict(values_0=g0.tolist(), values_1=g1.tolist(), error=e.tolist())
