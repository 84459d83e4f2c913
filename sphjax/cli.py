"""The solver's subcommands: `sphjax run [CASE] [--out DIR] [--set k=v ...]`, `sphjax ensemble`,
`sphjax plot DIR`. The `sphjax` command itself (and `calibrate`) is sphjax_cli.py."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from . import __version__
from .case import SCHEMA, CaseError


class Parser(argparse.ArgumentParser):
    """argparse's errors as the rest of the command's: one line `error: ...` and exit code 2,
    not its usage (2-10 lines that bury the message). The subcommands' parsers are made by
    add_parser with this class too (argparse passes the parent's class on); `python -m
    calibrate.twin` parses with it as well."""

    def error(self, message):
        self.exit(2, f"error: {message}; see {self.prog} --help\n")


def _run(args) -> int:
    from . import case, checks, runfolder

    if args.resume is not None:
        return _resume(args)
    cfg = case.load(args.case, args.set)  # validates everything before any JAX work
    out = check_out(args.out, f"runs/{cfg['name']}")
    for warning in checks.warnings(cfg):
        print(warning, file=sys.stderr)
    with runfolder.lock(out):  # a second run into `out` is refused before it clears anything
        fresh_out(out, RUN_FILES)
        run_case(cfg, out, progress=not args.quiet)
    return 0


def _resume(args) -> int:
    """`sphjax run --resume DIR`: the run in DIR, on from its last complete frame."""
    from . import runfolder

    out = Path(args.resume)
    if args.out is not None:
        raise CaseError(f"--out {args.out!r} with --resume: a resumed run writes into the "
                        f"folder it resumes ({out})")
    with runfolder.lock(out):
        cfg, status = runfolder.resume_config(out, args.case, args.set)
        if status == "complete":
            print(f"{out}: the run is complete ({cfg['name']}, t_end = {cfg['t_end']:g} s); "
                  f"nothing to resume", file=sys.stderr)
            return 0
        if not (status == "running" or status.startswith("interrupted")):
            raise CaseError(f"--resume {out}: the run stopped: {status}; a resume would stop "
                            f"there again: change the case and start a new run")
        run_case(cfg, out, progress=not args.quiet, resume=True)
    return 0


# the files a run / an ensemble writes (its own names: globs only over the time in a name),
# which a later one into the folder clears; the first is the sign of an earlier one there
RUN_FILES = ("run.h5", "run.xdmf", "summary.json", "resume.npz", "probes.csv", "probes.png",
             "snapshot_t[0-9]*.png", "vectors_t[0-9]*.png", "sediment_stations.png",
             "sediment_profiles.png", "kinetic_energy.png", "martin_moyce.png",
             "profiles_vs_rondon_loose.png", *(f"front_vs_{d}.png" for d in SCHEMA["plot.data"][2] if d))
ENSEMBLE_FILES = ("ensemble.h5", "ensemble.json", "ensemble_members.png",
                  "ensemble_stations.png", "ensemble_summary.png")


def fresh_out(out: Path, names) -> None:
    """Make `out`; if it holds an earlier output of the command (its `names[0]`, run.h5 or
    ensemble.h5), first remove that output's files (`names`): a shorter run's folder showed the
    earlier run's other pictures beside its own. A folder without one (a user's own, given as
    --out) is left as it is; no other file is touched. Called once the input is validated: a
    refusal makes or changes nothing."""
    out.mkdir(parents=True, exist_ok=True)
    if not (out / names[0]).is_file():
        return
    for pattern in names:
        for path in out.glob(pattern):
            if path.is_file() or path.is_symlink():
                path.unlink()


def check_out(text, default: str | None = None) -> Path | None:
    """--out (without it, `default`) as a directory that can be made or written into: refused
    now, not after the run or the fit (`sphjax calibrate` checks its --out with it too), when
    the empty name (once taken for the default) or a file on its path would end in a
    traceback."""
    if text is None and default is None:
        return None
    shown = f"--out {text!r}" if text is not None else f"--out (default {default!r})"
    path = Path(default if text is None else text)
    if text is not None and not text.strip():
        raise CaseError(f"{shown}: expected a directory name")
    existing = next(q for q in (path, *path.parents) if q.exists() or q.is_symlink())
    if not existing.is_dir():
        raise CaseError(f"{shown}: {str(existing)!r} is a file, not a directory; expected a "
                        f"directory (made if missing)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise CaseError(f"{shown}: the directory {str(existing)!r} is not writable")
    return path


def write_json(path: Path, data) -> None:
    """summary.json, ensemble.json, calibration.json: strict JSON (`json_ready`), indented."""
    path.write_text(json.dumps(json_ready(data), indent=2, allow_nan=False))


def json_ready(x):
    """NaN and inf as null (a one-frame run's rate, a short run's eq. 26 error): strict JSON,
    which json.dumps's NaN is not."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_ready(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def run_case(cfg, out: Path, *, progress=True, resume=False) -> dict:
    """Run a validated config into `out` (run.h5, run.xdmf, summary.json, PNGs; resume.npz,
    the carry to resume from, while it runs). resume: go on from out's resume.npz, after the
    frames of its run.h5 (`sphjax run --resume`). SIGTERM or Ctrl-C end it after the frame in
    progress (exit code 128 + the signal), a failed write (a full disk) with exit code 4, each
    with the frames written so far kept."""
    import jax

    if cfg["precision"] == "float64":
        jax.config.update("jax_enable_x64", True)
    from . import case, checkpoint, io, probes, rollout, runfolder

    scene, particles, params = case.build(cfg)
    print(f"{cfg['name']}: {scene.n_fluid} fluid + {scene.n_total - scene.n_fluid} boundary "
          f"particles, dt = {scene.dt:.3g} s, {scene.n_frames * scene.steps_per_frame} steps, "
          f"output -> {out}", file=sys.stderr)
    start = _resume_start(out, scene, particles) if resume else None
    path = out / ("run.h5.resume" if resume else "run.h5")
    writer = io.RunWriter(path, scene, particles, cfg, params, __version__)
    if resume:
        with io.open_run(out / "run.h5") as src:
            writer.copy_from(src, start["frame"] + 1)
        os.replace(path, out / "run.h5")   # (the open file goes on under its new name)
        writer.path = out / "run.h5"
        print(f"resuming at frame {start['frame']} (t = {float(start['state'].time):.6g} s) of "
              f"{scene.n_frames}", file=sys.stderr)
    records = []

    def save(k, state, nbrs, exclusions, counters):
        try:
            checkpoint.save(out, k, state, nbrs, exclusions=exclusions, counters=counters)
        except OSError as e:
            raise io.OutputError(f"writing {out / checkpoint.NAME} after frame {k} failed: "
                                 f"{e}") from None
    with runfolder.StopOnSignal() as signals:
        try:
            summary = rollout.simulate(
                scene, particles, params, progress=progress, start=start,
                on_frame=lambda k, s: writer.write(s, records), exclusions=records,
                on_checkpoint=save, stop_requested=signals.requested,
                **probes.recorder(cfg, particles, dt=scene.dt, write=writer.write_probes))
        except rollout.Unstable as e:
            writer.close(status=str(e), exclusions=e.exclusions)
            n = len(writer.times)
            kept = f" and the {len(e.exclusions)} exclusion(s) (/exclusions)" if e.exclusions else ""
            print(f"\nerror: {e}. The {n} frame(s) written so far{kept} are kept in "
                  f"{out / 'run.h5'}", file=sys.stderr)
            (out / checkpoint.NAME).unlink(missing_ok=True)
            plot_dir(out, cfg)
            raise SystemExit(3)
        except (rollout.Interrupted, KeyboardInterrupt) as e:
            t = writer.times[-1] if writer.times else 0.0
            why = str(e) or (f"interrupted at t = {t:.6g} s ({signals.reason or 'SIGINT'}; "
                             f"the frame in progress dropped)")
            writer.close(status=why, exclusions=records)
            print(f"\n{why}: the {len(writer.times)} complete frame(s) are kept in "
                  f"{out / 'run.h5'}; go on with `sphjax run --resume {out}`", file=sys.stderr)
            raise SystemExit(signals.exit_code)
        except io.OutputError as e:
            writer.abandon(str(e))
            print(f"\nerror: {e}. The {len(writer.times)} complete frame(s) are kept in "
                  f"{out / 'run.h5'}; free space, then `sphjax run --resume {out}`",
                  file=sys.stderr)
            raise SystemExit(4)
    writer.close(exclusions=summary["exclusions"])
    (out / checkpoint.NAME).unlink(missing_ok=True)
    if summary["excluded"]:
        print(f"{summary['excluded']} stray fluid particle(s) were excluded (stop_after_excluded "
              f"= {scene.stop_after_excluded:g} of {scene.n_fluid}): see summary.json "
              f"'exclusions' and run.h5 /exclusions", file=sys.stderr)
    summary.pop("final_state")
    summary.update(n_fluid=scene.n_fluid, n_total=scene.n_total, dt=scene.dt)
    if summary["worst_dt_ratio"] > DT_TOLERANCE:
        print(f"warning: dt = {scene.dt:.3g} s exceeded the stability bound of eq. 19-21 by "
              f"{summary['worst_dt_ratio']:.2f}x during the run; lower `dt_margin` (now "
              f"{cfg['dt_margin']}: dt is that fraction of the bound at t = 0)", file=sys.stderr)
    summary.update(plot_dir(out, cfg))
    write_json(out / "summary.json", summary)
    print(f"{summary['steps']} steps in {summary['wall_s']:.1f} s ({_rate(summary)})",
          file=sys.stderr)
    if "martin_moyce_front_error" in summary:
        print(f"Martin & Moyce eq. 26 error: front {_percent(summary['martin_moyce_front_error'])} "
              f"against Table 2 shifted by the experiment's start lag dT = "
              f"{summary['martin_moyce_start_lag_T']:g} (raw {_percent(summary['martin_moyce_front_error_raw'])}), "
              f"residual height {_percent(summary['martin_moyce_height_error'])}", file=sys.stderr)
    return summary


def _resume_start(out: Path, scene, particles) -> dict:
    """The carry of out's resume.npz (checkpoint.load), or one line on why there is none."""
    from . import checkpoint, rollout
    from .step import neighbor_search

    if checkpoint.frame_of(out) is None:
        raise CaseError(f"--resume {out}: no {checkpoint.NAME} (the run stopped before its "
                        f"first frame was complete): start it again without --resume")
    template = neighbor_search(scene).allocate(rollout.initial_state(scene, particles).position)
    return checkpoint.load(out, template)


def _rate(summary) -> str:
    """The rate after the first frame, or why there is none: a run of one frame has no frame
    that ran without compiling (rollout.simulate's rate is then NaN)."""
    rate, first = summary["particle_steps_per_s"], summary["first_chunk_s"]
    if not math.isfinite(rate):
        return (f"no particle-steps/s: the rate needs more than one frame, as the first "
                f"includes compilation: {first:.1f} s")
    return (f"{rate:.3g} fluid particle-steps/s after the first frame, which includes "
            f"compilation: {first:.1f} s")


def _percent(error: float) -> str:
    """An eq. 26 error, or why there is none (NaN: too few data points within the run)."""
    return f"{100 * error:.2f} %" if error == error else "n/a (too few data points in the run)"


DT_TOLERANCE = 1.25  # the bound already carries the safety factor cfl (0.25): warn past 1.25x
# (cfl scales dt and the bound alike, so it cannot lower this ratio; dt_margin does)


def plot_dir(out: Path, cfg=None, times=None) -> dict:
    """Write the default pictures of a run directory; returns the figures measured."""
    from . import case, io, plot

    path = out / "run.h5"
    run = io.read_run(path)  # a file that is not a run's: one line naming it
    if not len(run["time"]):
        raise CaseError(f"{path}: no frames (/time is empty): the run stopped before its first "
                        f"frame")
    if cfg is None:
        cfg = _config_of_run(path, run["attrs"])
    if times:
        check_times(times, run["time"], path)
    times = times or cfg["plot.times"] or list(run["time"][:: max(1, len(run["time"]) // 4)])
    plot.snapshots(run, times, out)
    plot.energy(run, out)
    figures = {}
    if cfg["observe.stations"] and len(run["time"]) > 1:
        figures["sediment_smooth_vs_naive_max_m"] = plot.sediment(
            run, cfg["observe.stations"], cfg["observe.profile_times"], out, h=case.h_of(cfg))
        plot.vectors(run, times[min(1, len(times) - 1)], out)
    if cfg["plot.data"] and len(run["time"]) > 1:
        figures["data_front_error"] = plot.front_vs_data(run, cfg["plot.data"], out)
    if cfg["plot.martin_moyce"] and len(run["time"]) > 1:
        _, err = plot.martin_moyce(run, out, g=cfg["gravity"])
        figures = dict(martin_moyce_front_error=err["front"],       # at the fixed start lag
                       martin_moyce_front_error_raw=err["front_raw"],
                       martin_moyce_start_lag_T=err["start_lag_T"],
                       martin_moyce_height_error=err["height"],
                       martin_moyce_front_best_shift_T=err["front_best_shift_T"],  # diagnostic
                       martin_moyce_front_error_shifted=err["front_shifted"])
    io.write_probes_csv(run, out / "probes.csv")  # [[probes]]: probes.csv and probes.png
    figures.update(plot.probes(run, out))
    return figures


def _config_of_run(path, attrs) -> dict:
    """The validated config a run was made with (case.of_run), or one line naming the file: a
    run.h5 without its case, or whose case is not valid TOML or not a valid case."""
    import tomllib

    from . import case, io

    for name, what in (("case", "the case file's text"), ("overrides", "the --set overrides")):
        if name not in attrs:
            raise CaseError(f"{path}: no `{name}` attribute ({what}); {io.RUN_FILE}")
    try:
        return case.of_run(attrs)
    except (tomllib.TOMLDecodeError, TypeError) as e:
        raise CaseError(f"{path}: the `case` attribute is not valid TOML ({e})") from None
    except CaseError as e:
        raise CaseError(f"{path}: the run's case is refused: {e}") from None


TIME_SLACK = 1e-6  # s: a time typed from a snapshot's name (3 decimals) is still in the run


def check_times(times, frames, path):
    """--times inside the run's frames: the nearest frame of a time outside them (before t = 0,
    after a stopped run's last frame, NaN) would be plotted under that frame's time."""
    first, last = float(frames[0]), float(frames[-1])
    for t in times:
        if not first - TIME_SLACK <= t <= last + TIME_SLACK:  # NaN fails both
            raise CaseError(f"--times {t:g}: expected times within the run's {len(frames)} "
                            f"frame(s), t = {first:g}..{last:g} s ({path})")


def _ensemble(args) -> int:
    from . import distributed

    out = check_out(args.out)  # the default, runs/<name>_ensemble, once the case is read
    # before anything computes; several processes: the same command in each (README)
    distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    if args.coordinator is None:
        distributed.cpu_devices()  # one process: a CPU device per core, a share of members each
    from . import checks, ensemble

    cfgs, keys, grid = ensemble.members(args.case, args.set, ensemble.parse_varies(args.vary))
    out = out or check_out(None, f"runs/{cfgs[0]['name']}_ensemble")
    for warning in checks.warnings(cfgs[0]):
        print(warning, file=sys.stderr)
    run_ensemble(cfgs, keys, grid, out, progress=not args.quiet)
    return 0


def run_ensemble(cfgs, keys, grid, out: Path, *, progress=True) -> dict:
    """Run validated member configs as one batch into `out` (ensemble.h5, summary PNGs/JSON).
    Several processes (after distributed.initialize): every process runs this, its own
    members on its own devices; only process 0 creates `out` and writes into it."""
    import jax

    if cfgs[0]["precision"] == "float64":
        jax.config.update("jax_enable_x64", True)
    from . import ensemble, io, rollout

    scene, particles, params = ensemble.batch(cfgs)
    rank, writer = jax.process_index(), None
    if rank == 0:
        print(f"{len(cfgs)} members of {cfgs[0]['name']} ({', '.join(keys)}), {scene.n_fluid} "
              f"fluid particles each, {jax.device_count()} device(s) in "
              f"{jax.process_count()} process(es)", file=sys.stderr)
        fresh_out(out, ENSEMBLE_FILES)
        writer = io.EnsembleWriter(out / "ensemble.h5", scene, particles, cfgs[0], keys, grid,
                                   [c["c0"] for c in cfgs], __version__)
    try:  # on_frame on every process: the frame is gathered from all of them
        summary = ensemble.simulate_ensemble(scene, particles, params, progress=progress,
                                             on_frame=lambda k, s: writer and writer.write(s))
    except rollout.Unstable as e:  # as a run stops: one line, exit 3, the frames kept
        b = e.member
        named = ", ".join(f"{k} = {v:g}" for k, v in zip(keys, grid[b]))
        message = str(e).replace(f"member {b}: ", f"member {b} ({named}): ", 1)
        kept = ""
        if writer:  # process 0; like summary.json, ensemble.json is for a finished batch
            writer.close(status=message)
            kept = (f". The {len(writer.times)} frame(s) written so far are kept in "
                    f"{out / 'ensemble.h5'}")
            if len(writer.times) > 1:
                _ensemble_pictures(cfgs[0], out)
        print(f"\nerror: {message}{kept}", file=sys.stderr)
        raise SystemExit(3)
    except Exception as e:
        if writer:
            writer.close(status=str(e))
        raise
    for key in ("final_states", "sharded_states"):
        summary.pop(key)
    local = summary.pop("local_members")
    if rank > 0:
        print(f"process {rank} of {jax.process_count()}: members {local} done in "
              f"{summary['wall_s']:.1f} s; process 0 writes {out}", file=sys.stderr)
        return summary
    writer.close()
    summary.update(_ensemble_pictures(cfgs[0], out))
    summary.update(keys=keys, values=grid.tolist())
    write_json(out / "ensemble.json", summary)
    print(f"{len(cfgs)} members in {summary['wall_s']:.1f} s on {summary['devices']} device(s) "
          f"(first chunk, with compilation: {summary['first_chunk_s']:.1f} s); process 0 ran "
          f"members {local}", file=sys.stderr)
    return summary


def _ensemble_pictures(cfg, out: Path) -> dict:
    """ensemble_members.png, and with observe.stations ensemble_stations.png and
    ensemble_summary.png; the figures of the latter."""
    from . import plot

    plot.ensemble_members(out / "ensemble.h5", out)
    stations = cfg["observe.stations"]
    if not stations:
        return {}
    times = cfg["observe.profile_times"] or [cfg["t_end"]]
    return plot.ensemble_summary(out / "ensemble.h5", stations, times, out,
                                 h=cfg["h_over_dp"] * cfg["dp"])


def _plot(args) -> int:
    out = Path(args.dir)
    if not (out / "run.h5").is_file():
        raise CaseError(f"{args.dir}: no run.h5 in this directory")
    figs = plot_dir(out, times=args.times)
    for k, v in figs.items():
        print(f"{k}: {v:.4f}")
    return 0


def add_parsers(sub):
    """The solver's subcommands (run, ensemble, plot) on an argparse subparsers object; the
    `sphjax` command (sphjax_cli.py, above this package and calibrate) adds `calibrate`."""
    r = sub.add_parser("run", help="run a case file (default: the packaged default case)")
    r.add_argument("case", nargs="?", default=None, help="case file (.toml)")
    r.add_argument("--out", help="output directory (default runs/<name>)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case key (dotted TOML path), e.g. --set dp=0.04")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    r.add_argument("--resume", metavar="DIR", help="go on with the stopped run in DIR from its "
                   "last complete frame (its case and overrides are read from DIR/run.h5)")
    r.set_defaults(func=_run)
    e = sub.add_parser("ensemble", help="run a batch of Params in one vmapped, sharded rollout")
    e.add_argument("case", nargs="?", default=None, help="case file (.toml)")
    e.add_argument("--vary", action="append", default=[], metavar="KEY=SPEC",
                   help="a:b:n (linear), log:a:b:n, or v1,v2,...; several give their product")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    e.add_argument("--out", help="output directory (default runs/<name>_ensemble)")
    e.add_argument("--quiet", action="store_true")
    e.add_argument("--coordinator", metavar="HOST:PORT",
                   help="several processes: the address process 0 listens on (README)")
    e.add_argument("--num-processes", type=int, metavar="P", help="several processes: P")
    e.add_argument("--process-id", type=int, metavar="I", help="several processes: 0..P-1")
    e.set_defaults(func=_ensemble)
    q = sub.add_parser("plot", help="write the pictures of a run directory")
    q.add_argument("dir")
    q.add_argument("--times", type=float, nargs="*", help="snapshot times, s")
    q.set_defaults(func=_plot)
