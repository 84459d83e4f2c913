"""Residual Jacobians in log-space, and the test that chooses between them (`--jacobian auto`).

- exact: `jax.jacfwd` through the rollout (one forward-mode pass, k tangents);
- finite differences: central, over a 5 % step, the 2k + 1 runs of the stencil as ONE batched
  rollout (`ForwardModel.forward_batch`): on the small calibration cases a Jacobian then costs a
  few single runs, not 2k + 1 of them.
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


def stencil(z, step: float = FD_STEP) -> np.ndarray:
    """The 2k + 1 points of a central difference in log-space: z, z + step e_i, z - step e_i."""
    z = np.asarray(z, float)
    e = step * np.eye(z.shape[0])
    return np.concatenate([z[None], z + e, z - e])


def from_stencil(r_batch, step: float = FD_STEP):
    """(r at z, J) from the residuals (2k + 1, n) at the stencil's points."""
    r = np.asarray(r_batch)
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
