"""An output folder as a run holds it: one writer at a time (`lock`), a clean end on SIGTERM
and Ctrl-C (`StopOnSignal`), and what `sphjax run --resume DIR` reads back (`resume_config`)."""
from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path

from .schema import CaseError


def replace_atomically(path: Path, write, *, durable: bool = True) -> None:
    """path's new content, whole or not at all: write(fh) fills a temporary file beside it
    (binary), which is renamed over path; on any failure it is removed and path keeps what it
    held (a kill mid-write leaves the old file, never half of the new one). durable: fsync the
    file and its folder first, so that the rename survives a power cut too (checkpoints; not
    the XDMF side file, rewritten every frame)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)
        except OSError:
            pass
        finally:
            os.close(folder)


def first_difference(then: dict, now: dict):
    """The first case key (internal `_` keys aside) whose validated value differs between two
    configs, or None: what a resume names when it refuses a changed case."""
    keys = [k for k in then if not k.startswith("_")]
    keys += [k for k in now if k not in then and not k.startswith("_")]
    return next((k for k in keys if then.get(k) != now.get(k)), None)

@contextlib.contextmanager
def lock(out: Path):
    """Hold `out` for this process: a second run, ensemble or resume into the same folder is
    refused in one line before it makes or clears anything. An flock on the folder itself (no
    file is left in it), so the kernel drops it when the holder dies, SIGKILL included: a
    killed run's folder can be resumed at once."""
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise CaseError(f"{out}: in use by another sphjax run, ensemble or resume; wait for it "
                        f"to end or give another --out (nothing in {out} was changed)") from None
    try:
        yield
    finally:
        os.close(fd)


class StopOnSignal:
    """While active, SIGTERM and SIGINT (Ctrl-C) ask the run to stop after the frame in
    progress (`requested` returns the signal's name; rollout.simulate asks after each frame),
    so the file is closed with every frame complete. A second one raises KeyboardInterrupt at
    once: the frame in progress is dropped. Off the main thread (where Python allows no
    handler) it does nothing."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self, stream=None):
        self.reason, self.signum, self.old = None, None, {}
        self.stream = stream or sys.stderr

    def requested(self):
        return self.reason

    def _handle(self, signum, frame):
        if self.reason is not None:
            raise KeyboardInterrupt
        self.signum, self.reason = signum, signal.Signals(signum).name
        print(f"\n{self.reason}: stopping after the frame in progress (again: stop now, "
              f"dropping it)", file=self.stream, flush=True)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for s, old in self.old.items():
            signal.signal(s, old)
        return False

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports a process the signal ended (130 for
        Ctrl-C, 143 for SIGTERM)."""
        return 128 + int(self.signum or signal.SIGINT)


def resume_config(out: Path, case_arg=None, sets=()):
    """(cfg, status) of the run in `out` to resume: its case and overrides as run.h5 keeps
    them, refused in one line when the case file it was made from has changed since (naming
    the first key that differs), or when a CASE or --set given with --resume differs from
    them (a --set is taken on top of the run's own). status: the run's status attribute
    ("complete": nothing to do)."""
    from . import case, io

    path = out / "run.h5"
    if not path.is_file():
        raise CaseError(f"--resume {out}: no run.h5 in this directory (nothing to resume)")
    try:
        with io.open_run(path) as f:
            attrs = io.root_attrs(f)
    except OSError as e:
        raise CaseError(f"--resume {out}: run.h5 cannot be read as HDF5 ({e})") from None
    if "case" not in attrs:
        raise CaseError(f"--resume {out}: run.h5 has no `case` attribute; {io.RUN_FILE}")
    stored, given = case.of_run(attrs), case.overrides_of(attrs)
    source = attrs.get("case_source", "")
    if case_arg is not None or sets:
        _same(stored, case.load(case_arg or source or None, given + list(sets)),
              "the CASE and --set given with --resume (on top of the run's own --set)")
    else:
        _unchanged(out, attrs, given)
    cfg = case.load_text(attrs["case"], given, source)
    return cfg, str(attrs.get("status", ""))


def resumable(out: Path, status: str, what: str, done: str) -> bool:
    """True when the run (or ensemble: `what`) in `out` with this status can go on: one that
    was killed ("running") or interrupted. A complete one says so (`done`) and is False; one
    that stopped (unstable, overflow, a failed write) is refused: the same carry would stop
    there again (a failed write: free space, then resume; its status starts "writing")."""
    if status == "complete":
        print(f"{out}: the {what} is complete ({done})", file=sys.stderr)
        return False
    if status == "running" or status.startswith(("interrupted", "writing")):
        return True
    raise CaseError(f"--resume {out}: the {what} stopped: {status}; a resume would stop there "
                    f"again: change the case and start a new {what}")


def _unchanged(out: Path, attrs: dict, given: list) -> None:
    """Refused in one line when the case file a run (or an ensemble) in `out` was made from
    (`case_source`: a path, or a packaged case's name) reads otherwise now; a file no longer
    there is not asked."""
    from . import case

    source = attrs.get("case_source", "")
    if not source or (Path(source).is_absolute() and not Path(source).is_file()):
        return
    try:
        now = case.load(source, given)
    except CaseError as e:
        raise CaseError(f"--resume {out}: the run's case {source} is refused now: {e}") from None
    _same(case.of_run(attrs), now, f"the case file {source} (changed since the run started)")


def _same(stored: dict, now: dict, what: str) -> None:
    """A one-line refusal naming the first key whose value differs between the run's config
    and `now`'s."""
    key = first_difference(stored, now)
    if key is not None:
        a, b = stored.get(key, "<absent>"), now.get(key, "<absent>")
        raise CaseError(f"--resume: {key} = {b!r} in {what}, but the run was made with "
                        f"{key} = {a!r}; start a new run (without --resume) to use it")


def resume_members(out: Path):
    """(cfgs, keys, grid, status) of the ensemble in `out` to resume, from its ensemble.h5:
    the case's text and overrides, each member's values of the varied keys."""
    from . import case, io

    path = out / "ensemble.h5"
    if not path.is_file():
        raise CaseError(f"--resume {out}: no ensemble.h5 in this directory (nothing to resume)")
    with io.open_run(path) as f:
        attrs = io.root_attrs(f)
        keys = [str(k) for k in f["ensemble"].attrs["keys"]]
        grid = f["ensemble/values"][()]
    given = case.overrides_of(attrs)
    _unchanged(out, attrs, given)
    cfgs = [case.load_text(attrs["case"], [*given, *(f"{k}={float(v)!r}" for k, v in
                                                      zip(keys, row))], attrs.get("case_source", ""))
            for row in grid]
    return cfgs, keys, grid, str(attrs.get("status", ""))
