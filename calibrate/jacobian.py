"""Residual Jacobians in log-space, and the test that chooses between them (`--jacobian auto`).

- exact: `jax.jacfwd` through the rollout (one forward-mode pass, k tangents);
- finite differences over a 5 % log-step, the runs of the stencil as ONE batched rollout
  (`Fit._res_batch`): forward differences in a fit (k + 1 runs: the point and one step up each
  parameter; their O(step) error, ~2.5 % of a column on a smooth response, is below what LM and
  the standard errors notice), central ones (2k + 1 runs, O(step^2)) on request. On this CPU a
  batch of B members costs about B single runs (vmap does not amortise on 2 cores, measured),
  so the forward stencil makes a Jacobian 4/7 of the central one's cost for three parameters.
The exact one is used while it agrees with finite differences; a chaotic rollout's exact
derivative follows its roughness instead of its trend (measured on the Rondon collapse over
0.7 s: d cost / d log tau_B = +171 by jacfwd, -103 by a 1 % difference, -72 by 10 %), and the
Birnbaum HBP rollout's blows up (entries of 1e17 where differences give O(1)).
"""
from __future__ import annotations

import numpy as np

FD_STEP = 0.05    # log-space step of the finite-difference stencil (5 %)
AGREE_TOL = 0.25  # |J_exact - J_fd| / |J_fd| per parameter column, at most, for "agree"
# |d r_i / d log p| above this is no physical sensitivity (residuals are relative, O(1)): the
# derivative of the rollout has blown up
MAX_SENSITIVITY = 1e6


def stencil(z, step: float = FD_STEP, central: bool = False) -> np.ndarray:
    """The points of a difference in log-space: z and z + step e_i (k + 1 points), and with
    central also z - step e_i (2k + 1)."""
    z = np.asarray(z, float)
    e = step * np.eye(z.shape[0])
    return np.concatenate([z[None], z + e] + ([z - e] if central else []))


def from_stencil(r_batch, step: float = FD_STEP, central: bool = False):
    """(r at z, J) from the residuals (k + 1 or 2k + 1, n) at the stencil's points."""
    r = np.asarray(r_batch)
    if not central:
        return r[0], ((r[1:] - r[0]) / step).T
    k = (r.shape[0] - 1) // 2
    return r[0], ((r[1:k + 1] - r[k + 1:]) / (2 * step)).T


def usable(J) -> bool:
    a = np.abs(np.asarray(J, float))
    return bool(np.all(np.isfinite(a)) and a.max(initial=0.0) <= MAX_SENSITIVITY)


def compare(J_exact, J_fd, r, names) -> dict:
    """Do the two Jacobians agree? Per parameter: the relative column difference
    |J_exact - J_fd| / |J_fd| (<= AGREE_TOL) and the sign of the gradient component J^T r (the
    direction LM goes). Returns dict(agree, reason, columns=[dict(name, rel_diff, grad_exact,
    grad_fd)])."""
    Je, Jf, r = (np.asarray(a, float) for a in (J_exact, J_fd, r))
    cols, bad = [], []
    for i, name in enumerate(names):
        ce, cf = Je[:, i], Jf[:, i]
        finite = bool(np.all(np.isfinite(ce)))
        rel = float(np.linalg.norm(ce - cf) / max(np.linalg.norm(cf), 1e-30)) if finite else None
        ge, gf = (float(ce @ r) if finite else None), float(cf @ r)
        cols.append(dict(name=name, rel_diff=rel, grad_exact=ge, grad_fd=gf))
        if not finite:
            bad.append(f"{name}: exact derivative not finite")
        elif not abs(ce).max(initial=0.0) <= MAX_SENSITIVITY:
            bad.append(f"{name}: exact derivative blown up (|d r/d log p| up to {abs(ce).max():.3g})")
        elif np.sign(ge) != np.sign(gf):
            bad.append(f"{name}: gradient sign differs (exact {ge:+.3g}, differences {gf:+.3g})")
        elif rel > AGREE_TOL:
            bad.append(f"{name}: exact and finite-difference columns differ by {100 * rel:.0f} % "
                       f"(> {100 * AGREE_TOL:.0f} %)")
    if bad:
        return dict(agree=False, reason="; ".join(bad), columns=cols)
    worst = max(c["rel_diff"] for c in cols)
    return dict(agree=True, columns=cols,
                reason=f"exact and finite-difference Jacobians agree (columns within "
                       f"{100 * worst:.1f} %, <= {100 * AGREE_TOL:.0f} %; gradient signs equal)")
