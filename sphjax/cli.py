"""The solver's subcommands: `sphjax run [CASE] [--out DIR] [--set k=v ...]`, `sphjax ensemble`,
`sphjax plot DIR`. The `sphjax` command itself (and `calibrate`) is sphjax_cli.py."""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path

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
        if runfolder.resumable(out, status, "run", f"{cfg['name']}, t_end = "
                               f"{cfg['t_end']:g} s; nothing to resume"):
            run_case(cfg, out, progress=not args.quiet, resume=True)
    return 0


# the files a run / an ensemble writes (its own names: globs only over the time in a name),
# which a later one into the folder clears; the first is the sign of an earlier one there
RUN_FILES = ("run.h5", "run.xdmf", "summary.json", "resume.npz", "probes.csv", "probes.png",
             "snapshot_t[0-9]*.png", "vectors_t[0-9]*.png", "sediment_stations.png",
             "sediment_profiles.png", "kinetic_energy.png", "martin_moyce.png",
             "profiles_vs_rondon_loose.png", *(f"front_vs_{d}.png" for d in SCHEMA["plot.data"][2] if d))
ENSEMBLE_FILES = ("ensemble.h5", "ensemble.json", "resume.npz", "ensemble_members.png",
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
    try:  # a file made and removed at once: os.access says yes to root on a read-only mount
        tempfile.TemporaryFile(dir=existing).close()
    except OSError as e:
        raise CaseError(f"{shown}: the directory {str(existing)!r} is not writable "
                        f"({e.strerror or e})") from None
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


def run_case(cfg, out: Path, **kw) -> dict:
    """Run a validated config into `out`: sphjax/runner.py's run_case."""
    from . import runner

    return runner.run_case(cfg, out, **kw)


def run_ensemble(cfgs, keys, grid, out: Path, **kw) -> dict:
    """Run validated member configs as one batch into `out`: sphjax/runner.py's."""
    from . import runner

    return runner.run_ensemble(cfgs, keys, grid, out, **kw)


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
    from . import checks, ensemble, runfolder

    if args.resume is not None:
        if args.case is not None or args.set or args.vary or args.out is not None:
            raise CaseError(f"--resume {args.resume}: give it alone (the case, --set, --vary "
                            f"and the folder are the ensemble's own, read from ensemble.h5)")
        out = Path(args.resume)
        cfgs, keys, grid, status = runfolder.resume_members(out)
        if runfolder.resumable(out, status, "ensemble", f"{len(cfgs)} members of "
                               f"{cfgs[0]['name']}; no member left to run"):
            run_ensemble(cfgs, keys, grid, out, progress=not args.quiet, resume=True)
        return 0
    cfgs, keys, grid = ensemble.members(args.case, args.set, ensemble.parse_varies(args.vary))
    out = out or check_out(None, f"runs/{cfgs[0]['name']}_ensemble")
    for warning in checks.warnings(cfgs[0]):
        print(warning, file=sys.stderr)
    run_ensemble(cfgs, keys, grid, out, progress=not args.quiet)
    return 0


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
    e.add_argument("--resume", metavar="DIR", help="go on with the stopped ensemble in DIR "
                   "from its last complete frame (all it ran with is read from DIR)")
    e.add_argument("--coordinator", metavar="HOST:PORT",
                   help="several processes: the address process 0 listens on (README)")
    e.add_argument("--num-processes", type=int, metavar="P", help="several processes: P")
    e.add_argument("--process-id", type=int, metavar="I", help="several processes: 0..P-1")
    e.set_defaults(func=_ensemble)
    q = sub.add_parser("plot", help="write the pictures of a run directory")
    q.add_argument("dir")
    q.add_argument("--times", type=float, nargs="*", help="snapshot times, s")
    q.set_defaults(func=_plot)
