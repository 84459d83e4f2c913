"""Twin experiment: synthetic observations from known Params, then fits from wrong starts.

    python -m calibrate.twin [--dp 0.02] [--t-end 0.3] [--noise 0.02] [--method lm]
    python -m calibrate.twin --write OBS.csv [--truth 0.3,30] [--obs-width 1.5] [--noise 0.01]

Synthetic sediment-height curves at x = 0.05 and 0.14 m of the lab case (every 0.02 s) from
(mu_B*, tau_B*); fits start from 3x and 1/3x the truth. Prints a JSON line per fit, and writes
them (twin.json) with each fit's own folder (start_3x/, start_0.333x/: calibration.json,
loss_history.png, fit_vs_observed.png, as `sphjax calibrate` writes them) into --out (default
runs/twin).
--write saves the observations as a CSV for `sphjax calibrate lab_gate --data OBS.csv` instead,
made as a measurement would differ from the model's observable: the column integral over a
bump --obs-width times the model's width (2h), times (1 + noise N(0, 1)) at a fixed seed.
Bad flags end in one line `error: ...` and exit code 2, all checked before any simulation.
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import jax
import numpy as np

from sphjax import case, compile_cache
from sphjax.case import CaseError
from sphjax import probes
from sphjax.cli import Parser, check_out, fresh_out, write_json

from . import observations, plots
from .cli import FIT_FILES, check_iters
from .evaluate import FitUnstable
from .fit import Fit, FitError
from .observations import Observations

# Both terms of the Bingham-Cross law matter at the scour's shear rates (10-100 1/s) for this
# truth: mu_B gdot ~ tau_B at gdot ~ 20 1/s, and the cap mu_max = 100 Pa s only acts near rest.
# (Measured: with mu_B = 0.5, tau_B = 50 and a cap of 10 Pa s the stress is ~tau_B wherever the
# bed flows, mu_B is not identifiable from heights, and fits from 1/3 of the truth stop at
# mu_B = 0.09 with an error of 3e-6: a valley in the landscape, correlation -0.94.)
TRUTH = {"sediment.mu_B": 1.0, "sediment.tau_B": 20.0}
BOUNDS = [[0.1, 10.0], [2.0, 200.0]]
CAP = 100.0  # mu_max, Pa s
EVERY = 0.02  # s between two synthetic observations, the first at EVERY


def synthetic(cfg, stations=(0.05, 0.14), every=EVERY, truth=TRUTH, noise=0.0, seed=0,
              width=1.0):
    t = np.arange(every, cfg["t_end"] + 1e-9, every)
    tt, xx = np.meshgrid(t, stations, indexing="ij")
    obs = Observations(("sediment_height",) * tt.size, tt.ravel(), xx.ravel(),
                       np.ones(tt.size), np.ones(tt.size))
    fit = Fit(cfg, obs, list(truth), bounds=[[v / 100, v * 100] for v in truth.values()])
    fit.model.b *= width   # the observable's bump width, read when the rollout is traced
    pred = np.asarray(fit._res(fit.to_z(list(truth.values())))[1][0])
    if noise:
        pred = pred * (1 + noise * np.random.default_rng(seed).standard_normal(pred.shape))
    return Observations(obs.quantity, obs.t, obs.x, pred, obs.weight)


def parser() -> Parser:
    ap = Parser(prog="python -m calibrate.twin", description=__doc__.splitlines()[0])
    ap.add_argument("--dp", type=float, default=0.02)
    ap.add_argument("--t-end", type=float, default=0.3)
    ap.add_argument("--noise", type=float, default=0.0)
    ap.add_argument("--method", default="lm", choices=("lm", "adam"))
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--x64", action="store_true")
    ap.add_argument("--out", default=None, help="the fits' folder (default runs/twin)")
    ap.add_argument("--write", default=None, help="save the observations as this CSV, no fit")
    ap.add_argument("--truth", default=None, help="MU_B,TAU_B (default: TRUTH); with --write")
    ap.add_argument("--obs-width", type=float, default=None,
                    help="the observable's width / the model's (default 1); with --write")
    return ap


def parse_truth(text):
    """--truth MU_B,TAU_B -> {name: value}, TRUTH without it."""
    if text is None:
        return dict(TRUTH)
    try:
        values = [float(v) for v in text.split(",")]
        if len(values) != len(TRUTH) or not all(0 < v < math.inf for v in values):
            raise ValueError
    except ValueError:
        raise CaseError(f"--truth {text!r}: expected MU_B,TAU_B: two finite numbers > 0 "
                        f"(Pa s, Pa), e.g. --truth 1,20") from None
    return dict(zip(TRUTH, values))


def check_write(text):
    """--write: a file that can be made, in a folder that is there or can be made (`write`
    makes it), refused before the simulation."""
    if text is None:
        return None
    path = Path(text)
    if not text.strip() or path.is_dir():
        raise CaseError(f"--write {text!r}: {'a directory; ' if text.strip() else ''}expected "
                        f"a file name (a CSV)")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:  # the first that is there
        folder = folder.parent
    if not folder.is_dir():
        raise CaseError(f"--write {text!r}: {str(folder)!r} is not a folder; expected a file "
                        f"in one")
    if not os.access(folder, os.W_OK | os.X_OK) or path.exists() and not os.access(path, os.W_OK):
        raise CaseError(f"--write {text!r}: not writable")
    return path


def check_flags(a):
    """Every flag, before any simulation: -> (the case's config, the truth to write)."""
    check_write(a.write)
    if a.write and a.out is not None:
        raise CaseError(f"--out {a.out!r}: names the fits' folder; --write makes no fit (give "
                        f"one of them)")
    if not a.write:
        check_out(a.out, "runs/twin")
    check_iters(a.iters)
    if not 0 <= a.noise < math.inf:
        raise CaseError(f"--noise {a.noise:g}: expected a finite relative noise >= 0 (the "
                        f"observations are scaled by 1 + noise N(0, 1))")
    if not a.write and (a.truth is not None or a.obs_width is not None):
        given = f"--truth {a.truth!r}" if a.truth is not None else f"--obs-width {a.obs_width:g}"
        raise CaseError(f"{given}: shapes the written observations; give it with --write (the "
                        f"fits use TRUTH and the model's width)")
    if a.obs_width is not None and not 0 < a.obs_width < math.inf:
        raise CaseError(f"--obs-width {a.obs_width:g}: expected a finite factor > 0 (the "
                        f"observable's width / the model's)")
    truth = parse_truth(a.truth)
    if not 0 < a.dp < math.inf:
        raise CaseError(f"--dp {a.dp:g}: expected a finite particle spacing > 0, m")
    if not EVERY <= a.t_end < math.inf:
        raise CaseError(f"--t-end {a.t_end:g}: expected a finite time >= {EVERY:g} s (the "
                        f"first synthetic observation; they are every {EVERY:g} s)")
    try:
        return case.load("lab_gate", overrides(a)), truth
    except CaseError as e:
        raise CaseError(f"--dp {a.dp:g} --t-end {a.t_end:g}: the lab_gate case refuses them: "
                        f"{e}") from None


def overrides(a):
    over = [f"dp={a.dp}", f"t_end={a.t_end}", f"sediment.mu_max={CAP}"]
    return (over + ['precision="float64"']) if a.x64 else over


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    try:
        cfg, truth = check_flags(a)
        compile_cache.enable()
        if a.x64:
            jax.config.update("jax_enable_x64", True)
        if a.write:
            write(a, cfg, truth)
        else:
            fits(a, cfg)
    except (CaseError, FitError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 3 if isinstance(e, FitUnstable) else 2  # 3: as `sphjax calibrate`
    return 0


def write(a, cfg, truth):
    width = 1.0 if a.obs_width is None else a.obs_width
    obs = synthetic(cfg, truth=truth, noise=a.noise, width=width)
    mu, tau = truth.values()
    Path(a.write).parent.mkdir(parents=True, exist_ok=True)
    observations.save(obs, a.write, comment=(
        f"twin of lab_gate: {' '.join(overrides(a))}, truth mu_B {mu:g}, tau_B {tau:g}, "
        f"observable width x{width:g}, noise {a.noise:g} (seed 0)"))
    print(f"{len(obs)} observations -> {a.write}")


STARTS = (3.0, 1.0 / 3.0)  # the fits' starts, times the truth


def fits(a, cfg):
    obs = synthetic(cfg, noise=a.noise)
    truth = np.array(list(TRUTH.values()))
    out = check_out(a.out, "runs/twin")
    units = observations.units(probes.column_units(cfg["probes"]))
    rows = []
    for start in STARTS:
        fit = Fit(cfg, obs, list(TRUTH), bounds=BOUNDS)
        res = fit.run(method=a.method, iters=a.iters, p_init=truth * start,
                      log=lambda s: print(s, flush=True))
        rel = np.asarray(res["fitted"]) / truth - 1
        z = (np.asarray(res["fitted"]) - truth) / np.asarray(res["standard_errors"])
        rows.append(dict(start=start, noise=a.noise, fitted=res["fitted"],
                         rel_error=rel.tolist(), standard_errors=res["standard_errors"],
                         z_scores=z.tolist(), iterations=len(res["history"]),
                         wall_s=res["wall_s"], traces=fit.traces,
                         correlation=res["correlation"][0][1]))
        print(json.dumps(rows[-1]))
        folder = out / f"start_{start:.3g}x"
        fresh_out(folder, FIT_FILES)
        write_json(folder / "calibration.json", res)
        plots.all(res, obs, folder, units)
    write_json(out / "twin.json", dict(case=overrides(a), truth=TRUTH, fits=rows))
    print(f"{len(rows)} fits -> {out}")


if __name__ == "__main__":
    sys.exit(main())
