"""`sphjax calibrate CASE --data FILE|DATASET [--params k1,k2] [--method lm|adam] [--iters N]
[--jacobian auto|ad|fd] [--start auto|case|global] [--refine DP|auto|none] [--horizon T[,T...]]
[--loss eq26|lsq] [--lr A]
[--window T] [--landscape N] [--landscape-factor F] [--bounds KEY=LO:HI ...] [--set k=v ...]
[--out DIR]`, and `sphjax calibrate --resume DIR`: a fit killed on the way, continued from its
checkpoint in DIR (calibrate/checkpoint.py) to the result it would have had. The choices it
makes where no flag is given: calibrate/defaults.py; its stages: calibrate/stages.py."""
from __future__ import annotations

import argparse
import copy
import math
import sys
from pathlib import Path

from sphjax.case import CaseError
from sphjax.cli import check_out  # --out as a run's

from .stages import FIT_FILES, next_jacobian  # noqa: F401  (calibrate.twin's, the tests')


# the arguments' defaults, filled in by `with_defaults` rather than by argparse, so that the
# flags a user gave can be told from the rest (--resume takes no other)
DEFAULTS = dict(case=None, data=None, params="sediment.mu_B,sediment.tau_B", method="lm",
                iters=30, jacobian="auto", start="auto", refine="auto", horizon=None,
                loss="eq26", lr=0.1, window=None, landscape=0, landscape_factor=3.0, bounds=[],
                set=[], out=None)


def add_parser(sub):
    c = sub.add_parser("calibrate", help="fit Params (default mu_B, tau_B) to observations")
    c.add_argument("case", nargs="?")
    c.add_argument("--data", help="observation CSV (calibrate/observations.py) "
                   "or a shipped data set: rondon_loose, birnbaum")
    c.add_argument("--params", help=f"the Params keys to fit (default {DEFAULTS['params']})")
    c.add_argument("--method", choices=("lm", "adam"), help="default lm")
    c.add_argument("--iters", type=int,
                   help="iteration cap (default 30; LM stops earlier on its own rules)")
    c.add_argument("--jacobian", choices=("auto", "ad", "fd"),
                   help="LM Jacobian: exact (jacfwd), batched forward differences, or auto: the "
                   "exact one while it agrees with differences")
    c.add_argument("--start", choices=("auto", "case", "global"),
                   help="start from the case's values, or from the best point of a batched "
                   "coarse grid over the bounds (rough costs); auto (default): the grid for up "
                   "to three parameters, unless a fitted parameter is given with --set "
                   "(calibrate/defaults.py)")
    c.add_argument("--refine", metavar="DP|auto|none",
                   help="fit at this coarse dp first, then at the case's dp from its optimum; "
                   "auto (default): at sqrt(2) dp when one run at dp is expensive "
                   "(calibrate/defaults.py)")
    c.add_argument("--horizon", metavar="T[,T...]",
                   help="a curriculum: fit the observations up to T s first (shorter rollouts), "
                   "then up to each next T, then all of them, each from the last optimum")
    c.add_argument("--loss", choices=("eq26", "lsq"))
    c.add_argument("--lr", type=float, help="Adam step in log-space (default 0.1)")
    c.add_argument("--window", type=float, help="truncate gradients every T s")
    c.add_argument("--landscape", type=int,
                   help="N x N grid of the first two params around the fitted values")
    c.add_argument("--landscape-factor", type=float,
                   help="the grid spans fitted/F .. fitted*F (log-spaced; default 3)")
    c.add_argument("--bounds", action="append", metavar="KEY=LO:HI",
                   help="box for one fitted parameter (default: per law, calibrate/defaults.py "
                        "bounds_for: a flow index [0.5, 1.5], a viscosity 10x either side of "
                        "the start and below half the cap (at least 2x the start), anything "
                        "else 100x)")
    c.add_argument("--set", action="append", metavar="KEY=VALUE")
    c.add_argument("--out")
    c.add_argument("--resume", metavar="DIR",
                   help="continue the fit whose checkpoint is in DIR (its --out; "
                   "calibrate/checkpoint.py) where it stopped, with its own arguments: give no "
                   "other")
    c.set_defaults(func=main)   # the flags' defaults: DEFAULTS (`with_defaults`)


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
        if not math.isfinite(hi):  # the box is in log-space: an infinite side has no log
            raise CaseError(f"--bounds {spec!r}: HI = {hi}: expected a finite upper bound")
        if key in given:  # (the later one silently won)
            raise CaseError(f"--bounds {spec!r}: {key} is given twice (--bounds "
                            f"{key}={given[key][0]:g}:{given[key][1]:g} before)")
        given[key] = [lo, hi]
    return given


def parse_refine(text):
    """--refine DP|auto|none -> a float dp, "auto" or None."""
    if text in ("auto", "none"):
        return None if text == "none" else text
    try:
        dp = float(text)
        if not 0 < dp < math.inf:
            raise ValueError
    except ValueError:
        raise CaseError(f"--refine {text!r}: expected a coarse particle spacing dp > 0, "
                        f"'auto' or 'none'") from None
    return dp


def check_refine(refine, cfg):
    """A coarse stage's dp must be coarser than the case's: a finer one is no first guess, and
    costs more than the fit it would speed up."""
    if refine is not None and not refine > cfg["dp"]:
        raise CaseError(f"--refine {refine:g}: not coarser than the case's dp = {cfg['dp']:g}; "
                        f"expected a coarse dp > {cfg['dp']:g}, 'auto' or 'none'")


def check_iters(iters):
    """--iters (here and in `python -m calibrate.twin`): argparse reads any int."""
    if iters < 0:
        raise CaseError(f"--iters {iters}: expected a whole number >= 0 (0: evaluate the start "
                        f"only)")


def check_numbers(args):
    """The numeric flags argparse reads as any int or float (nan, inf, negative included)."""
    check_iters(args.iters)
    if not 0 < args.lr < math.inf:
        raise CaseError(f"--lr {args.lr:g}: expected a finite step > 0 (Adam's, in log-space)")
    if args.window is not None and not 0 < args.window < math.inf:
        raise CaseError(f"--window {args.window:g}: expected a finite time > 0, s (the interval "
                        f"the gradients are cut at)")


def parse_horizon(text, t_last):
    """--horizon T1,T2,... -> increasing times in (0, t_last), the last observation's time."""
    if text is None:
        return []
    try:
        ts = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        ts = None
    if not ts or any(not 0 < t < t_last for t in ts) or any(b <= a for a, b in zip(ts, ts[1:])):
        raise CaseError(f"--horizon {text!r}: expected increasing times in s, each > 0 and "
                        f"before the last observation (t = {t_last:g} s)")
    return ts


def check_landscape(n, factor, names):
    if n and n < 2:
        raise CaseError(f"--landscape {n}: expected 0 (none) or a grid of N >= 2")
    if n and len(names) < 2:
        raise CaseError(f"--landscape {n}: needs two or more --params (got {len(names)}: "
                        f"{','.join(names)})")
    if not 1 < factor < math.inf:
        raise CaseError(f"--landscape-factor {factor:g}: expected a factor > 1")


def load_observations(data, cfg, loss="eq26"):
    """--data: a CSV file checked against the case (its run, tank and probes, and for eq. 26
    no zero value), or a data set."""
    from sphjax import probes

    from . import observations

    phases = {b["phase"] for b in cfg["blocks"]}
    if Path(data).is_file():
        return observations.load(data, t_end=cfg["t_end"], probes=probes.columns(cfg["probes"]),
                                 tank_length=cfg["tank.length"], relative=loss == "eq26",
                                 phases=phases)
    obs = observations.from_dataset(data, t_end=cfg["t_end"])
    for q in sorted(set(obs.quantity)):
        if (why := observations.missing_phase(q, phases)):
            raise CaseError(f"--data {data}: its {q} observations cannot be fitted: {why}")
    return obs


def load_levels(case_source, cfg, sets, refine, horizons):
    """[(label, config, horizon)]: the horizon curriculum on the first level, then each level
    (the coarse one, if any, then the case's dp) on every observation. Every config is loaded,
    so validated, here: before the fit starts and before any output is made."""
    from sphjax import case

    levels = [(f"dp {cfg['dp']:g}", cfg)]
    if refine is not None:
        try:
            coarse = case.load(case_source, sets + [f"dp={refine:g}"])
        except CaseError as e:
            raise CaseError(f"--refine {refine:g}: the coarse stage is refused: {e}") from None
        levels.insert(0, (f"coarse dp {refine:g}", coarse))
    first_label, first_cfg = levels[0]
    return ([(f"{first_label}, t <= {t:g} s", first_cfg, t) for t in horizons]
            + [(label, level_cfg, None) for label, level_cfg in levels])


def with_defaults(args):
    """The calibrate arguments as a Namespace of DEFAULTS' keys, each given or its default."""
    filled = {k: getattr(args, k, None) for k in DEFAULTS}
    return argparse.Namespace(**{k: v if v is not None else copy.copy(DEFAULTS[k])
                                 for k, v in filled.items()})


def given(args):
    """The arguments a user gave (DEFAULTS' keys), in order."""
    return [k for k in DEFAULTS if getattr(args, k, None) is not None]


def main(args) -> int:
    from sphjax.distributed import cpu_devices

    cpu_devices()   # first, before anything starts JAX's backend: a device per core
    import jax

    from sphjax import runfolder

    from . import checkpoint, stages

    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    ck = source = None
    if args.resume is not None:
        if not args.resume.strip():
            raise CaseError("--resume '': expected the directory of the fit to resume")
        found = checkpoint.for_resume(Path(args.resume), given(args), log)
        if found is None:
            return 0   # complete: nothing to do
        ck, args, source = found
    else:
        args = with_defaults(args)
        if args.data is None:
            # (argparse's words: --data is not required of `--resume DIR`, whose fit has one)
            raise CaseError("the following arguments are required: --data; see sphjax "
                            "calibrate --help")
        source = args.case
    with checkpoint.case_source(source, ck.head["case"] if ck else None) as source:
        plan = prepare(args, source, log)
    if plan["cfg"]["precision"] == "float64":   # only once the input is known good
        jax.config.update("jax_enable_x64", True)
    out = plan["out"]
    with runfolder.lock(out):  # a second fit (or run) into `out` is refused before it writes
        if ck is None:
            if checkpoint.unfinished(out):
                log(f"note: {out} held the checkpoint of an unfinished fit: this fit replaces "
                    f"it (--resume {out} would have continued that one)")
            ck = checkpoint.Checkpoint.new(out, checkpoint.head(args, plan["cfg"]),
                                           args.jacobian)
        else:
            log(f"resuming the fit in {out} " + ck.position(plan["levels"]))
        ck.save()
        res, fit = stages.fit_stages(args, plan, ck, log)
        stages.finish(args, plan, ck, res, fit, log)
    return 0


def prepare(args, source, log):
    """Everything a fit is made of, validated before any of it runs: dict(names, cfg, obs,
    bounds, levels, chosen (the defaults' notes), start_mode, out). `source`: the case to load
    (args.case, or a resumed fit's copy of it)."""
    from sphjax import case, checks

    from . import defaults
    from .fit import Fit

    names = [n.strip() for n in args.params.split(",") if n.strip()]
    Fit.check_names(names)
    check_numbers(args)
    out = check_out(args.out)
    bounds = parse_bounds(args.bounds, names)
    check_landscape(args.landscape, args.landscape_factor, names)
    refine = parse_refine(args.refine)
    sets = list(args.set)
    cfg = case.load(source, sets)
    obs = load_observations(args.data, cfg, args.loss)
    t_last = float(obs.t.max())  # a fit's runs end at the last observation
    horizons = parse_horizon(args.horizon, t_last)
    Fit.check_in_case(cfg, names)   # before the defaults read the case's values
    Fit.check_start(names, [cfg[n] for n in names])
    extra, cap_note = defaults.cap_for(cfg, sets, names)
    if extra:
        sets += extra
        cfg = case.load(source, sets)
    law_bounds, bounds_note = defaults.bounds_for(cfg, names, bounds)
    bounds = {**law_bounds, **bounds}
    start_mode, start_note = args.start, None
    if start_mode == "auto":
        start_mode, start_note = defaults.start_for(names, args.set)
    refine_note = None
    if refine == "auto":
        refine, refine_note = defaults.refine_for(cfg, t_last)
    check_refine(refine, cfg)
    levels = load_levels(source, cfg, sets, refine, horizons)
    chosen = [f"precision {cfg['precision']}"] + [
        x for x in (cap_note, bounds_note, start_note, refine_note) if x]
    log("defaults (calibrate/defaults.py; a flag overrides each): " + "; ".join(chosen))
    if start_mode == "case":  # (the grid's points lie inside the bounds; a default box holds
        for n in names:       # the case's value: only a --bounds can leave it out)
            lo, hi = bounds.get(n, (cfg[n], cfg[n]))
            if not lo <= cfg[n] <= hi:
                log(f"note: {n}'s start {cfg[n]:g} lies outside its bounds {lo:g}..{hi:g}: the "
                    f"fit starts from {min(max(cfg[n], lo), hi):g}")
    said = []   # each level's warnings (the coarse stage's lattice too), each once
    for label, level_cfg, _ in levels:
        for warning in checks.warnings(level_cfg):
            if warning not in said:
                said.append(warning)
                log(warning if level_cfg is cfg else f"{warning} (the {label} stage)")
    return dict(names=names, cfg=cfg, obs=obs, bounds=bounds, levels=levels, chosen=chosen,
                start_mode=start_mode, out=out or Path(f"runs/{cfg['name']}_calibration"))
