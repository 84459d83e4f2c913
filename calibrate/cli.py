"""`sphjax calibrate CASE --data FILE|DATASET [--params k1,k2] [--method lm|adam] [--iters N]
[--jacobian ad|fd] [--loss eq26|lsq] [--lr A] [--window T] [--landscape N] [--landscape-factor F]
[--bounds KEY=LO:HI ...] [--set k=v ...] [--out DIR]`."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from sphjax.case import CaseError


def add_parser(sub):
    c = sub.add_parser("calibrate", help="fit Params (default mu_B, tau_B) to observations")
    c.add_argument("case", nargs="?", default=None)
    c.add_argument("--data", required=True, help="observation CSV (calibrate/observations.py) "
                   "or a shipped data set: rondon_loose, birnbaum")
    c.add_argument("--params", default="sediment.mu_B,sediment.tau_B")
    c.add_argument("--method", default="lm", choices=("lm", "adam"))
    c.add_argument("--iters", type=int, default=15)
    c.add_argument("--jacobian", default="ad", choices=("ad", "fd"),
                   help="LM Jacobian: autodiff (jacfwd) or central differences (chaotic rollouts)")
    c.add_argument("--loss", default="eq26", choices=("eq26", "lsq"))
    c.add_argument("--lr", type=float, default=0.1, help="Adam step in log-space")
    c.add_argument("--window", type=float, default=None, help="truncate gradients every T s")
    c.add_argument("--landscape", type=int, default=0,
                   help="N x N grid of the first two params around the fitted values")
    c.add_argument("--landscape-factor", type=float, default=3.0,
                   help="the grid spans fitted/F .. fitted*F (log-spaced)")
    c.add_argument("--bounds", action="append", default=[], metavar="KEY=LO:HI",
                   help="box for one fitted parameter (default: [value / 100, 100 value])")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    c.add_argument("--out", default=None)
    c.set_defaults(func=main)


def parse_bounds(specs, names):
    """--bounds KEY=LO:HI (repeatable) -> {key: [lo, hi]} (Fit gives the others its default)."""
    given = {}
    for spec in specs:
        key, _, text = spec.partition("=")
        key = key.strip()
        if key not in names:
            raise CaseError(f"--bounds {spec!r}: {key!r} is not a fitted parameter "
                            f"(--params {','.join(names)})")
        try:
            lo, hi = (float(v) for v in text.split(":"))
            if not 0 < lo < hi:
                raise ValueError
        except ValueError:
            raise CaseError(f"--bounds {spec!r}: expected KEY=LO:HI with 0 < LO < HI") from None
        given[key] = [lo, hi]
    return given


def check_landscape(n, factor, names):
    if n and n < 2:
        raise CaseError(f"--landscape {n}: expected 0 (none) or a grid of N >= 2")
    if n and len(names) < 2:
        raise CaseError(f"--landscape {n}: needs two or more --params (got {len(names)}: "
                        f"{','.join(names)})")
    if not factor > 1:
        raise CaseError(f"--landscape-factor {factor:g}: expected a factor > 1")


def json_ready(x):
    """NaN and inf (a singular covariance, a failed landscape member) as null: strict JSON."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(args) -> int:
    import jax

    from sphjax import case, probes

    from . import observations, plots
    from .fit import Fit

    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    names = [n.strip() for n in args.params.split(",") if n.strip()]
    bounds = parse_bounds(args.bounds, names)
    check_landscape(args.landscape, args.landscape_factor, names)
    # float64 unless asked otherwise (--set precision="float32" is ~2x faster): a derivative
    # through tens of thousands of steps keeps more digits. (Float32 Jacobians were once NaN;
    # the cause, the wall pressure's num/den^2, is fixed: sphjax/boundaries.py.)
    sets = list(args.set)
    if not any(s.split("=", 1)[0].strip() == "precision" for s in sets):
        sets.append('precision="float64"')
    cfg = case.load(args.case, sets)
    if Path(args.data).is_file():
        obs = observations.load(args.data, t_end=cfg["t_end"],
                                probes=probes.columns(cfg["probes"]))
    else:
        obs = observations.from_dataset(args.data, t_end=cfg["t_end"])
    for warning in case.warnings(cfg):
        log(warning)
    if cfg["precision"] == "float64":   # only once the input is known good
        jax.config.update("jax_enable_x64", True)
    fit = Fit(cfg, obs, names, loss=args.loss, window=args.window, bounds=bounds)
    out = Path(args.out or f"runs/{cfg['name']}_calibration")
    out.mkdir(parents=True, exist_ok=True)
    log(f"calibrating {', '.join(names)} of {cfg['name']} ({fit.scene.n_fluid} particles) on "
        f"{len(obs)} observations, {args.method}")
    res = fit.run(method=args.method, iters=args.iters, lr=args.lr, jacobian=args.jacobian,
                  log=log)
    if args.landscape:
        res["landscape"] = fit.landscape(res["fitted"], factor=args.landscape_factor,
                                         n=args.landscape, log=log)
    (out / "calibration.json").write_text(json.dumps(json_ready(res), indent=2, allow_nan=False))
    plots.all(res, obs, out)
    for n, v, s in zip(names, res["fitted"], res["standard_errors"]):
        log(f"{n} = {v:.5g} +- {s:.2g}")
    log(f"error {res['error']:.4g} after {len(res['history'])} iterations, "
        f"{res['wall_s']:.1f} s -> {out}")
    return 0
