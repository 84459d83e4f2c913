"""The stages of `sphjax calibrate`'s fit (calibrate/cli.py `load_levels`: a horizon curriculum,
a coarse dp, the case's dp), each from the last one's optimum, kept in the fit's checkpoint as
they go (calibrate/checkpoint.py), and the files a finished fit writes."""
from __future__ import annotations

import math

from sphjax.cli import fresh_out, write_json  # the files as a run's

# what a fit writes; an earlier fit's in the folder are cleared (a fit without --landscape
# showed the earlier one's landscape.png beside its own pictures)
FIT_FILES = ("calibration.json", "loss_history.png", "fit_vs_observed.png", "landscape.png")


def next_jacobian(jacobian, why, res, label):
    """(jacobian, why) for the stage after `label`: once an auto check there chose differences,
    the later stages (finer dp, longer horizon: rollouts no smoother) start on them too,
    without another check (the Birnbaum fit's at dp 0.006 took 58 s, a sixth of the fit);
    an exact Jacobian that agreed is checked again at the next stage."""
    if jacobian != "auto":
        return jacobian, why
    checked = next((h["jacobian"] for h in res["history"] if "check" in h["jacobian"]), None)
    if checked is None or checked["used"] != "fd":
        return jacobian, why
    return "fd", f"auto: the {label} stage's check found {checked['reason']}"


def fit_stages(args, plan, ck, log):
    """Each stage's fit from the last one's optimum, from where the checkpoint `ck` stands (a
    new fit's: the first stage's start), saving it at every stage boundary, after the global
    start's grid and at every iteration. Returns (the last stage's result with the stages' and
    the grid's records, the last stage's Fit)."""
    import jax

    from . import observations
    from .fit import Fit

    st, names, obs = ck.state, plan["names"], plan["obs"]
    res, fit = st["last"], None
    for k, (label, level_cfg, horizon) in enumerate(plan["levels"]):
        if k < st["stage"]:
            continue   # done before the fit was resumed: its record is in st["stages"]
        level_obs = observations.until(obs, horizon) if horizon is not None else obs
        fit = Fit(level_cfg, level_obs, names, loss=args.loss, window=args.window,
                  bounds=plan["bounds"], log=log)
        fit.regrow(ck.grown(k))
        jacobian, why = st["jacobian"], st["why"]
        log(f"calibrating {', '.join(names)} of {plan['cfg']['name']} at {label} "
            f"({fit.scene.n_fluid} particles, dt {fit.scene.dt:.3g} s) on {len(level_obs)} "
            f"observations, {args.method}, jacobian {jacobian}{f' ({why})' if why else ''}, "
            f"{jax.local_device_count()} {jax.default_backend()} device(s)")
        grid_s = 0.0
        if plan["start_mode"] == "global" and k == 0:
            if st["start"] is None:
                start = fit.global_start(log=log)
                ck.save(start=start, p_init=start["best"], grown=[k, list(fit.grown)])
            grid_s = st["start"]["wall_s"]
        res = fit.run(method=args.method, iters=args.iters, lr=args.lr, jacobian=jacobian,
                      p_init=st["p_init"], log=log, why=why, resume=ck.loop(k),
                      save=lambda loop, k=k, fit=fit: ck.save(loop=loop,
                                                              grown=[k, list(fit.grown)]))
        res["wall_s"] += grid_s
        stages = st["stages"] + [dict(label=label, dp=fit.scene.dp, horizon=horizon,
                                      observations=len(level_obs), fitted=res["fitted"],
                                      error=res["error"], wall_s=res["wall_s"],
                                      iterations=len(res["history"]), jacobian=jacobian,
                                      pattern_searches=res["pattern_searches"])]
        jacobian, why = next_jacobian(jacobian, why, res, label)
        ck.save(stage=k + 1, stages=stages, last=res, t_all=st["t_all"] + res["wall_s"],
                p_init=res["fitted"], jacobian=jacobian, why=why, grown=[k, list(fit.grown)],
                loop=None)
    if fit is None:   # every stage was done before the resume: the last one's Fit, as it was
        k = len(plan["levels"]) - 1
        label, level_cfg, horizon = plan["levels"][k]
        fit = Fit(level_cfg, observations.until(obs, horizon) if horizon is not None else obs,
                  names, loss=args.loss, window=args.window, bounds=plan["bounds"], log=log)
        fit.regrow(ck.grown(k))
    res = dict(res)
    if len(st["stages"]) > 1:
        res["stages"], res["wall_s"] = st["stages"], st["t_all"]
    if st["start"]:
        res["global_start"] = st["start"]
    return res, fit


def finish(args, plan, ck, res, fit, log):
    """calibration.json, the pictures and the summary lines of a fitted `res`; the checkpoint
    marked complete."""
    from sphjax import probes

    from . import observations, plots, report

    names, out, cfg = plan["names"], plan["out"], plan["cfg"]
    res["defaults"] = plan["chosen"]
    res["jacobian"] = args.jacobian   # as asked; each stage's own in res["stages"]
    if args.landscape:
        res["landscape"] = fit.landscape(res["fitted"], factor=args.landscape_factor,
                                         n=args.landscape, log=log)
    res["bounds"] = [[math.exp(float(a)), math.exp(float(b))]  # the last stage's box
                     for a, b in zip(fit.lo, fit.hi)]
    res["identifiability"] = report.identifiability(names, res["fitted"],
                                                    res["standard_errors"], res["correlation"],
                                                    bounds=res["bounds"],
                                                    started_global=plan["start_mode"] == "global")
    fresh_out(out, FIT_FILES)  # only now: a refused or failed fit leaves none of them
    write_json(out / "calibration.json", res)
    plots.all(res, plan["obs"], out, observations.units(probes.column_units(cfg["probes"])))
    ck.done()
    for line in res["identifiability"]:
        log(line)
    log(f"error {res['error']:.4g} after {len(res['history'])} iterations, "
        f"{res['wall_s']:.1f} s of fit -> {out}")
