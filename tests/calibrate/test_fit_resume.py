"""`sphjax calibrate --resume DIR`: a fit killed (SIGKILL) after its second iteration and resumed
ends where the uninterrupted fit ends, to the bit; a finished fit is left alone; a resume with
other flags, without a checkpoint or with a changed case or data file is refused in one line;
a trial step whose rollout goes unstable is rejected and the fit goes on. And the checkpoint's
arrays round-trip bit for bit in float32 and float64.

The fit: gravity on the coarse lab case (235 particles, 0.04 s) against sediment heights far
below the model's, so that LM raises gravity by its largest step (a factor e) each time, into
rollouts that blow up (near 1,200 m/s^2 here): trials rejected as unstable, Broyden updates
and computed Jacobians. Its neighbour list has the headroom (capacity_multiplier 1.5) that
the default 1.25 gains by growing at iteration 1's trial: the growth would compile every
program twice; a resume's `regrow` of a grown list is checked on its own (without it a fit
resumed after a growth would differ: the fit on the grown list ends at gravity 763.89, on
the roomier one at 763.88)."""
import concurrent.futures
import contextlib
import fcntl
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from calibrate import checkpoint, optim
from sphjax_cli import main

SETS = ["dp=0.03", "t_end=0.04", "sediment.mu_max=100", "gravity=200",
        "neighbors.capacity_multiplier=1.5"]
FLAGS = ["--params", "gravity", "--start", "case", "--refine", "none", "--iters", "7",
         "--jacobian", "fd", "--bounds", "gravity=1:1500"]


def fit_inputs(folder):
    """A copy of the lab case's file, observations that pull gravity up (written once: a fit
    may be reading them), and the command's arguments (without --out)."""
    folder.mkdir(parents=True, exist_ok=True)
    case_file, csv = folder / "lab.toml", folder / "obs.csv"
    if not csv.is_file():
        case_file.write_text(resources.files("sphjax").joinpath("cases/lab_gate.toml")
                             .read_text())
        csv.write_text("quantity,t,x,value\n" + "".join(
            f"sediment_height,{t},{x},0.03\n" for t in (0.01, 0.02, 0.03, 0.04)
            for x in (0.05, 0.14)))
    argv = ["calibrate", str(case_file), "--data", str(csv), *FLAGS]
    for s in SETS:
        argv += ["--set", s]
    return case_file, csv, argv


def kill_after_second_iteration(argv, out):
    """The fit in a subprocess, SIGKILLed once it has logged iteration 1 and checkpointed the
    start of iteration 2 (or later). Returns the checkpoint it left."""
    # the suite's compilation cache (JAX_COMPILATION_CACHE_DIR) and its JAX config (part of a
    # program's key there: without it the subprocess compiled the single run anew)
    env = dict(os.environ, JAX_NUMPY_RANK_PROMOTION=jax.config.jax_numpy_rank_promotion)
    proc = subprocess.Popen([sys.executable, "-m", "sphjax_cli", *argv, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=env)
    watchdog = threading.Timer(180, proc.kill)
    watchdog.start()
    try:
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("iter   1 "):
                break
        assert lines and lines[-1].startswith("iter   1 "), "".join(lines)
        while proc.poll() is None:
            try:
                ck = json.loads((out / checkpoint.NAME).read_text())
            except (OSError, ValueError):   # (written by os.replace: never a part of one)
                ck = None
            if ck and ck["loop"] and ck["loop"]["it"] >= 2:
                break
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    finally:
        watchdog.cancel()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL, "the fit ended before it was killed"
    return json.loads((out / checkpoint.NAME).read_text())


@pytest.fixture(scope="session")
def fits(tmp_path_factory):
    """The fit killed in a subprocess (`kill_after_second_iteration`, into killed/) and, at the
    same time (XLA compiles on one core), run through in this process (into whole/): dict(argv
    without --out, killed, the checkpoint it was killed with, whole, the log of the whole fit).
    Once per session: under pytest-xdist the first worker to ask makes them in the session's
    shared temporary folder while the other waits on a lock (both compiling it, each at half
    speed, took twice as long)."""
    shared = os.environ.get("PYTEST_XDIST_WORKER") is not None
    root = (tmp_path_factory.getbasetemp().parent / "fit_resume" if shared
            else tmp_path_factory.mktemp("fit_resume"))
    root.mkdir(exist_ok=True)
    with open(root / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        _, _, argv = fit_inputs(root / "inputs")
        if not (root / "log.txt").is_file():
            with concurrent.futures.ThreadPoolExecutor(1) as pool:
                killing = pool.submit(kill_after_second_iteration, argv, root / "killed")
                err = io.StringIO()
                with contextlib.redirect_stderr(err):
                    assert main(argv + ["--out", str(root / "whole")]) == 0
                (root / "killed.json").write_text(json.dumps(killing.result()))
            (root / "log.txt").write_text(err.getvalue())
    return dict(argv=argv, killed=root / "killed", whole=root / "whole",
                checkpoint=json.loads((root / "killed.json").read_text()),
                log=(root / "log.txt").read_text())


def test_a_killed_fit_resumes_to_the_uninterrupted_result_and_then_is_left_alone(fits, capsys):
    out, ck, whole = fits["killed"], fits["checkpoint"], fits["whole"]
    assert not ck["complete"] and ck["stage"] == 0 and ck["loop"]["it"] >= 2
    assert ck["grown"] == [0, []]   # (no growth: the list's headroom, see the module)
    assert not (out / "calibration.json").exists()
    it = ck["loop"]["it"]

    assert main(["calibrate", "--resume", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"resuming the fit in {out} from stage 1/1 (dp 0.03), at iteration {it}" in err
    assert f"resumed at iteration {it} (of at most 7) from gravity = " in err
    ref = json.loads((whole / "calibration.json").read_text())
    res = json.loads((out / "calibration.json").read_text())
    assert len(ref["history"]) == 7
    # everything the same (fitted values, standard errors, covariance, history, stop reason,
    # evaluation counts, neighbour capacity, predictions) but the wall-clock time
    assert {k for k in ref if ref[k] != res[k]} == {"wall_s"}
    assert res["fitted"] == ref["fitted"] and res["standard_errors"] == ref["standard_errors"]
    assert [(h["params"], h["error"]) for h in res["history"]] == [
        (h["params"], h["error"]) for h in ref["history"]]
    assert json.loads((out / checkpoint.NAME).read_text())["complete"]

    # finished: a resume says so and touches nothing
    before = (out / "calibration.json").stat().st_mtime_ns
    assert main(["calibrate", "--resume", str(out)]) == 0
    assert "the fit is complete" in capsys.readouterr().err
    assert (out / "calibration.json").stat().st_mtime_ns == before


class Killed(Exception):
    """Raised in place of Fit.run: the fit stopped after its first checkpoint."""


def test_resume_refuses_other_flags_no_checkpoint_and_a_changed_case_or_data(
        tmp_path, capsys, monkeypatch):
    """Each a one-line error, exit code 2, before any fit runs (Fit.run raises Killed here: a
    resume that passes its checks gets that far); a case changed in its comments only, or gone,
    goes on (from the checkpoint's copy of it)."""
    from calibrate.fit import Fit

    def killed(self, **kw):
        raise Killed

    monkeypatch.setattr(Fit, "run", killed)
    case_file, csv, argv = fit_inputs(tmp_path)
    out = tmp_path / "fit"
    with pytest.raises(Killed):
        main(argv + ["--out", str(out)])
    assert not checkpoint.read(out)["complete"]
    capsys.readouterr()

    def refused(*extra):
        assert main(["calibrate", "--resume", str(out), *extra]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert lines[-1].startswith("error: "), lines
        return lines[-1]

    assert "--iters was given too" in refused("--iters", "3")
    assert "CASE was given too" in refused(str(case_file))
    assert "--set was given too" in refused("--set", "dp=0.02")
    (tmp_path / "empty").mkdir()
    assert main(["calibrate", "--resume", str(tmp_path / "empty")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --resume {tmp_path / 'empty'}: no checkpoint there (fit_checkpoint.json): "
        f"nothing to resume")

    text = case_file.read_text()
    case_file.write_text(text.replace("c0 = 35.0", "c0 = 40.0"))
    line = refused()
    assert line.startswith(f"error: --resume {out}: the case {case_file} has changed since "
                           f"the checkpoint: c0 = 40.0, was 35.0"), line
    case_file.write_text("# a comment\n" + text)
    with pytest.raises(Killed):
        main(["calibrate", "--resume", str(out)])
    assert "differs from the checkpoint's copy only outside its values" in capsys.readouterr().err

    case_file.unlink()   # gone: the checkpoint's copy of it
    with pytest.raises(Killed):
        main(["calibrate", "--resume", str(out)])
    assert f"the case file {case_file} is gone: the fit goes on with the checkpoint's copy" in (
        capsys.readouterr().err)

    case_file.write_text(text)
    csv.write_text(csv.read_text().replace("0.03\n", "0.031\n", 1))
    line = refused()
    assert f"its --data file {csv} has changed since the checkpoint" in line, line


def test_an_unstable_trial_is_rejected_and_the_fit_goes_on(fits):
    """LM's trial at e x the last gravity blows the coarse run up: that trial (not the point it
    came from) is rejected, with a log line naming it, and the fit goes on from the last point
    with more damping, to later accepted steps and a finite error."""
    whole, log = fits["whole"], fits["log"]
    res = json.loads((whole / "calibration.json").read_text())
    hist = res["history"]
    unstable = [i for i, h in enumerate(hist) if "trial_unstable" in h]
    assert unstable and all(not hist[i]["accepted"] for i in unstable)
    first = unstable[0]
    assert hist[first]["trial_unstable"].startswith("at gravity = ")
    assert "unstable at step " in hist[first]["trial_unstable"]
    assert any(h["accepted"] for h in hist[first + 1:])   # and LM moved on afterwards
    assert res["stop_reason"] == "iteration cap (7)" and len(hist) == 7
    assert np.isfinite(res["error"]) and res["fitted"][0] > hist[first]["params"][0]
    lines = [s for s in log.splitlines() if "went unstable" in s]
    assert len(lines) == len(unstable)
    assert lines[0].startswith("  the trial step to gravity = ")
    assert lines[0].endswith("rejected, LM goes on with more damping")


def test_regrow_redoes_the_growth_of_the_lists():
    """A resumed stage's Fit gets the lists its interrupted one had grown to (`grown`, kept in
    the checkpoint): the same slots and sub-lists, so the same programs and sums."""
    from calibrate.fit import Fit
    from calibrate.observations import Observations
    from sphjax import case

    cfg = case.load("lab_gate", SETS[:3])
    obs = Observations(("sediment_height",) * 2, np.array([0.02, 0.04]), np.full(2, 0.05),
                       np.ones(2), np.ones(2))
    grown, fresh = (Fit(cfg, obs, ["gravity"], log=lambda s: None) for _ in range(2))
    for kind in ("slots", "sublists", "slots"):
        grown._grow(kind)
    fresh.regrow(list(grown.grown))
    assert fresh.grown == grown.grown == ("slots", "sublists", "slots")
    assert fresh.capacity_multiplier == grown.capacity_multiplier == 1.25 ** 2
    assert fresh.model.capacity == grown.model.capacity > Fit(cfg, obs, ["gravity"]).model.capacity
    for a, b in [(fresh.model.nbrs0, grown.model.nbrs0), (fresh.model.nbrs0_ad,
                                                         grown.model.nbrs0_ad)]:
        assert jax.tree.map(np.shape, a) == jax.tree.map(np.shape, b)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_checkpoint_arrays_round_trip_bit_for_bit(dtype, tmp_path, request):
    if dtype == "float64":
        request.getfixturevalue("x64")
    rng = np.random.default_rng(0)
    a = jnp.asarray(np.concatenate([rng.standard_normal(5), [np.inf, -0.0, 1e-30, np.nan]]),
                    dtype)
    data = dict(z=a, J=a.reshape(3, 3), lm=optim.LMState(a[0], a[1], a[5], a[3]),
                adam=optim.AdamState(jnp.asarray(3, jnp.int32), a[:2], a[2:4]),
                single=(a, a[:2]), hist=[dict(error=float(a[0]), params=[float(a[1])])])
    checkpoint.write(tmp_path / "c.json", data)
    back = checkpoint.decode(json.loads((tmp_path / "c.json").read_text()))
    assert back["z"].dtype == dtype and back["J"].shape == (3, 3)
    for x, y in [(data["z"], back["z"]), (data["single"][1], back["single"][1]),
                 (data["adam"].m, back["adam"].m), (data["lm"].cost, back["lm"].cost)]:
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
    assert isinstance(back["lm"], optim.LMState) and back["adam"].step.dtype == jnp.int32
    assert back["hist"] == data["hist"] and list(tmp_path.iterdir()) == [tmp_path / "c.json"]
