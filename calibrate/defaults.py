"""What a plain `sphjax calibrate` chooses where the user gives no flag, per rheology law.

Each choice is printed at the start of the fit and kept in calibration.json (`defaults`):
- precision float32 (the case's): finite differences over a 5 % step need no more, and the exact
  Jacobian is only used where it agrees with them (calibrate/jacobian.py); float64 is ~2x slower.
- the viscosity cap sediment.mu_max, fixed once per fit (it sets dt through the viscous limit
  0.125 h^2 rho / mu_max): the largest of the case's cap, CAP_OVER times the start's viscosity
  scale (K for hbp, mu_B for the Bingham laws), so the fitted law is not clipped where the
  material flows, and the cap that costs nothing, whose viscous limit equals the acoustic step
  at this dp. (The Birnbaum HBP fit needed mu_max 100 Pa s by hand: its K fitted to 26 Pa s^n
  against the case's cap of 20. Rondon's case cap of 5 Pa s clips the Bingham-Cross rest
  viscosity 1000 mu_B over most of the bounds: measured, the coarse grid's best point was then a
  plateau where every residual's derivative is zero.)
- bounds in log-space: a flow index n in [0.5, 1.5] (shear thinning to thickening, the range
  of suspensions), a viscosity (K, mu_B) a factor 10 either side of the start and below half
  the cap, a yield stress a factor 100 either side (the least known a priori), anything else a
  factor 100 (Fit's default).
- multi-fidelity (`--refine auto`): when one run at the case's dp costs more than REFINE_ABOVE
  particle-steps (~10 s here), a first stage at sqrt(2) dp (half the particles, 0.7x the steps:
  about a third of the cost) and the fine fit from its optimum. Measured on Birnbaum at dp
  0.006 (BENCHMARKS.md): the fine fit alone from the case's start ran into the yield-stress
  bound (4.0 % after 15 min); from the coarse optimum it ended at 1.95 % in 17.6 min in all.
- the start (`--start auto`): the best point of the coarse grid over the bounds (Fit.global_start)
  for up to GRID_MAX fitted parameters, unless the user gave a fitted parameter's start with
  --set (then that start: a twin from a chosen point, a refit from a known optimum). Measured
  on 2026-12-24 (BENCHMARKS.md, "Calibration in minutes"): Rondon dp 0.006 from the case's start
  0.374, from the grid 0.304; the lab-case twin 0.974 % against 0.909 %; Birnbaum dp 0.0084
  1.56 % against 1.58 % (+54 s), dp 0.006 1.87 % against 1.92 % (-104 s). Beyond GRID_MAX the grid's 2^k points cost more than they have been shown to
  buy.
"""
from __future__ import annotations

import math

from sphjax import case, integrate

CAP_OVER = 10.0
GRID_MAX = 3        # fitted parameters up to which --start auto starts from the coarse grid
REFINE_ABOVE = 1e7  # particle-steps of one run at the case's dp, above which --refine auto refines
VISCOSITY = {"hbp": "sediment.K", "bingham": "sediment.mu_B", "bingham_cross": "sediment.mu_B",
             "cross": "sediment.mu_B", "newtonian": "sediment.mu_B"}


def _given(sets, key):
    return any(s.split("=", 1)[0].strip() == key for s in sets)


def cap_for(cfg, sets, names):
    """(extra --set entries, note) for the viscosity cap; none when the user set it or no
    sediment parameter is fitted."""
    if _given(sets, "sediment.mu_max") or not any(n.startswith("sediment.") for n in names):
        return [], None
    law, cap = cfg["sediment.law"], cfg["sediment.mu_max"]
    key = VISCOSITY[law]
    h = case.h_of(cfg)
    dt_acoustic = integrate.step_bound(
        h, max_accel=cfg["gravity"] or 1.0, max_c=cfg["c0"], max_m=0.0, min_rho_over_mu=math.inf,
        alpha=cfg["alpha"], beta=cfg["beta"], cfl=cfg["cfl"])
    free = float(f"{0.125 * h * h * cfg['sediment.rho0'] / dt_acoustic:.2g}")
    scale = CAP_OVER * cfg[key]
    want = max(cap, scale, free)
    why = ("the case's" if want == cap else
           f"{CAP_OVER:g}x the start's {key} = {cfg[key]:g}" if want == scale else
           f"the largest cap whose viscous limit leaves dt at its acoustic bound at dp {cfg['dp']:g}")
    note = (f"sediment.mu_max {want:g} Pa s ({why}; case {cap:g}, {CAP_OVER:g}x {key} {scale:g}, "
            f"free cap {free:g}; fixed for the fit)")
    return ([f"sediment.mu_max={want:g}"] if want != cap else []), note


def bounds_for(cfg, names, given):
    """{name: [lo, hi]} for the fitted names the user gave no --bounds, and a note."""
    out = {}
    cap = cfg["sediment.mu_max"]
    for n in names:
        if n in given:
            continue
        v = cfg[n]
        if n == "sediment.n":
            out[n] = [min(0.5, v / 1.5), max(1.5, 1.5 * v)]
        elif n in ("sediment.K", "sediment.mu_B"):
            out[n] = [v / 10, max(min(10 * v, cap / 2), 2 * v)]
        elif n == "sediment.tau_B":
            out[n] = [v / 100, 100 * v]
    note = ", ".join(f"{n} {lo:.3g}..{hi:.3g}" for n, (lo, hi) in out.items())
    return out, (f"bounds {note}" if note else None)


def refine_for(cfg, t_last):
    """(coarse dp or None, note) for --refine auto: t_last, the last observation's time (a run's
    length in the fit)."""
    scene, _, _ = case.build(cfg)
    cost = scene.n_fluid * t_last / scene.dt
    if cost <= REFINE_ABOVE:
        return None, None
    coarse = float(f"{cfg['dp'] * math.sqrt(2):.3g}")
    return coarse, (f"a coarse stage at dp {coarse:g} first (one run at dp {cfg['dp']:g} is "
                    f"{cost:.2g} particle-steps > {REFINE_ABOVE:.0e}; --refine none skips it)")


def start_for(names, sets):
    """("global" or "case", note) for --start auto; sets: the user's own --set entries."""
    given = [n for n in names if _given(sets, n)]
    if given:
        return "case", (f"start at the values given with --set ({', '.join(given)}; "
                        f"--start global for the coarse grid)")
    if len(names) > GRID_MAX:
        return "case", (f"start at the case's values (more than {GRID_MAX} parameters; "
                        f"--start global for the coarse grid)")
    return "global", ("start at the best point of a coarse grid over the bounds (--start case "
                      "for the case's values)")
