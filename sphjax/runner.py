"""A run's and an ensemble's whole course into their folder: build, write frame by frame,
checkpoint, stop cleanly on a signal, an instability or a failed write, pictures and summary
at the end. The command line (sphjax/cli.py) parses and validates, then calls these."""
from __future__ import annotations

import contextlib
import math
import os
import sys
from pathlib import Path

from . import __version__
from .cli import ENSEMBLE_FILES, fresh_out, plot_dir, write_json
from .schema import CaseError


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
    start = _resume_start(out, scene, particles, "run") if resume else None
    path = out / ("run.h5.resume" if resume else "run.h5")
    writer = io.RunWriter(path, scene, particles, cfg, params, __version__)
    if resume:
        _continue_file(writer, out / "run.h5", start)
        print(f"resuming at frame {start['frame']} (t = {float(start['state'].time):.6g} s) of "
              f"{scene.n_frames}", file=sys.stderr)
    records = []

    def save(k, state, nbrs, exclusions, counters):
        checkpoint.save(out, k, state, nbrs, exclusions=exclusions, counters=counters)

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
    resumed = (f" (resumed after frame {summary['resumed_from_frame']}: {summary['steps_run']} "
               f"of its {summary['steps']} steps)" if resume else "")
    print(f"{summary['steps_run']} steps in {summary['wall_s']:.1f} s{resumed} ({_rate(summary)})",
          file=sys.stderr)
    if "martin_moyce_front_error" in summary:
        print(f"Martin & Moyce eq. 26 error: front {_percent(summary['martin_moyce_front_error'])} "
              f"against Table 2 shifted by the experiment's start lag dT = "
              f"{summary['martin_moyce_start_lag_T']:g} (raw {_percent(summary['martin_moyce_front_error_raw'])}), "
              f"residual height {_percent(summary['martin_moyce_height_error'])}", file=sys.stderr)
    return summary


def _resume_start(out: Path, scene, particles, what: str) -> dict:
    """The carry of out's resume.npz (checkpoint.load), or one line on why there is none.
    what: "run" or "ensemble"."""
    from . import checkpoint, rollout
    from .step import neighbor_search

    if checkpoint.frame_of(out) is None:
        raise CaseError(f"--resume {out}: no {checkpoint.NAME} (the {what} stopped before its "
                        f"first frame was complete): start it again without --resume")
    template = neighbor_search(scene).allocate(rollout.initial_state(scene, particles).position)
    return checkpoint.load(out, template)


def _continue_file(writer, path: Path, start: dict) -> None:
    """A resume's file: the complete frames of the earlier `path` up to the carry's, copied
    into the new writer's file, which then takes its place (the open file goes on under its
    new name)."""
    from . import io

    with io.open_run(path) as src:
        _check_frames(src, start, path)
        writer.copy_from(src, start["frame"] + 1)
    os.replace(writer.path, path)
    writer.renamed(path)


def _check_frames(src, start: dict, path: Path) -> None:
    """The file holds the carry's frame, at its time: a kill cannot part them (the frame is
    written before its carry), a power cut before the file reached the disk can."""
    frame, n = start["frame"], src["time"].shape[0]
    t = float(start["state"].time.reshape(-1)[0])
    if n <= frame or abs(float(src["time"][frame]) - t) > 1e-6 * max(1.0, abs(t)):
        raise CaseError(f"--resume: {path} holds {n} complete frame(s), but resume.npz is the "
                        f"carry of frame {frame} (t = {t:.6g} s): the two do not match (a power "
                        f"cut before the file reached the disk?); start the run again")


def _rate(summary) -> str:
    """The rate after the first frame, or why there is none: a run of one frame has no frame
    that ran without compiling (rollout.simulate's rate is then NaN)."""
    rate, first = summary["particle_steps_per_s"], summary["first_chunk_s"]
    if first is None:  # a resume of a run killed after its last frame: nothing left to run
        return "no step left to run"
    if not math.isfinite(rate):
        return (f"no particle-steps/s: the rate needs more than one frame, as the first "
                f"includes compilation: {first:.1f} s")
    realloc = summary.get("reallocation_s", 0.0)
    extra = (f"; left out too, {summary['reallocations_here']} reallocation(s): {realloc:.1f} s, "
             f"their chunks redone and compiled again" if realloc > 0 else "")
    return (f"{rate:.3g} fluid particle-steps/s after the first frame, which includes "
            f"compilation: {first:.1f} s{extra}")


def _percent(error: float) -> str:
    """An eq. 26 error, or why there is none (NaN: too few data points within the run)."""
    return f"{100 * error:.2f} %" if error == error else "n/a (too few data points in the run)"


DT_TOLERANCE = 1.25  # the bound already carries the safety factor cfl (0.25): warn past 1.25x
# (cfl scales dt and the bound alike, so it cannot lower this ratio; dt_margin does)


def run_ensemble(cfgs, keys, grid, out: Path, *, progress=True, resume=False) -> dict:
    """Run validated member configs as one batch into `out` (ensemble.h5, summary PNGs/JSON;
    resume.npz, the batch's carry, while it runs). Several processes (after
    distributed.initialize): every process runs this, its own members on its own devices; only
    process 0 creates `out` and writes into it. resume: on from out's resume.npz, after the
    frames of its ensemble.h5 (`sphjax ensemble --resume`). One process: SIGTERM and Ctrl-C
    end it after the frame in progress, as a run."""
    import jax

    if cfgs[0]["precision"] == "float64":
        jax.config.update("jax_enable_x64", True)
    from . import checkpoint, ensemble, io, rollout, runfolder

    scene, particles, params = ensemble.batch(cfgs)
    rank, writer = jax.process_index(), None
    start = _resume_start(out, scene, particles, "ensemble") if resume else None
    held = runfolder.lock(out) if rank == 0 else contextlib.nullcontext()
    signals = runfolder.StopOnSignal() if jax.process_count() == 1 else contextlib.nullcontext()
    with held, signals:
        if rank == 0:
            print(f"{len(cfgs)} members of {cfgs[0]['name']} ({', '.join(keys)}), {scene.n_fluid} "
                  f"fluid particles each, {jax.device_count()} device(s) in "
                  f"{jax.process_count()} process(es)", file=sys.stderr)
            if not resume:
                fresh_out(out, ENSEMBLE_FILES)
            path = out / ("ensemble.h5.resume" if resume else "ensemble.h5")
            writer = io.EnsembleWriter(path, scene, particles, cfgs[0], keys, grid,
                                       [c["c0"] for c in cfgs], __version__)
            if resume:
                _continue_file(writer, out / "ensemble.h5", start)
                print(f"resuming every member at frame {start['frame']} of {scene.n_frames}",
                      file=sys.stderr)

        def save(k, states, nbrs, counters):
            if rank == 0:
                checkpoint.save(out, k, states, nbrs, counters=counters)

        try:  # on_frame on every process: the frame is gathered from all of them
            summary = ensemble.simulate_ensemble(
                scene, particles, params, progress=progress, start=start, on_checkpoint=save,
                on_frame=lambda k, s: writer and writer.write(s),
                stop_requested=getattr(signals, "requested", None))
        except io.OutputError as e:  # as a run's: exit 4, the frames kept, resumable
            writer.abandon(str(e))
            print(f"\nerror: {e}. The {len(writer.times)} complete frame(s) are kept in "
                  f"{out / 'ensemble.h5'}; free space, then `sphjax ensemble --resume {out}`",
                  file=sys.stderr)
            raise SystemExit(4)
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
        except (rollout.Interrupted, KeyboardInterrupt) as e:
            why = str(e) or (f"interrupted ({getattr(signals, 'reason', None) or 'SIGINT'}; "
                             f"the frame in progress dropped)")
            if writer:
                writer.close(status=why)
            print(f"\n{why}: the complete frames are kept in {out / 'ensemble.h5'}; go on "
                  f"with `sphjax ensemble --resume {out}`", file=sys.stderr)
            raise SystemExit(getattr(signals, "exit_code", 130))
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
        (out / checkpoint.NAME).unlink(missing_ok=True)
        summary.update(_ensemble_pictures(cfgs[0], out))
        summary.update(keys=keys, values=grid.tolist())
        write_json(out / "ensemble.json", summary)
        print(f"{len(cfgs)} members in {summary['wall_s']:.1f} s on {summary['devices']} device(s) "
              f"(first chunk, with compilation: {summary['first_chunk_s'] or 0:.1f} s); process 0 ran "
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


