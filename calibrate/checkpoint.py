"""A fit's checkpoint, DIR/fit_checkpoint.json, kept up to date as `sphjax calibrate` goes, so
that `sphjax calibrate --resume DIR` continues a fit that was killed (a laptop closed, a
cluster job out of time) where it stopped instead of from zero, to the same result.

It is rewritten at every stage boundary, after the global start's grid and at the top of every
LM/Adam iteration (`Fit.run`'s save), each time whole and atomically (a temporary file in DIR,
fsynced, then renamed over it: a kill mid-write leaves the previous checkpoint). It holds
- the command's arguments (the parsed flags, defaults filled in), the case file's text and
  where it was read from, the --data file's path and sha256: `--resume DIR` needs no flag,
  and refuses a case or data file changed since;
- the stage in progress (an index into cli.load_levels), the records of the stages done and
  the last one's full result, the global start's, the next stage's start and Jacobian mode,
  the neighbour-list growth of the stage's Fit (`Evaluations.regrow`);
- the loop state of `Fit.run` (fit.LOOP: the iterate z, the optimiser's state, J and the
  Broyden counter, the single run's residuals, the counters, the history, ...).
Arrays are stored with their dtype (float32 under a float32 case, float64 under precision =
"float64") and their floats as JSON numbers, which Python writes as the shortest text that
reads back to the same float64: every float32 and float64 round-trips bit for bit (NaN and inf
as JSON's non-standard NaN/Infinity, which json reads back). At the end the file is rewritten
marked complete, with the arguments only.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from sphjax import case
from sphjax.case import CaseError
from sphjax.runfolder import first_difference, replace_atomically

from . import optim

NAME = "fit_checkpoint.json"
VERSION = 1
STATES = {"LMState": optim.LMState, "AdamState": optim.AdamState}


def encode(x):
    """x (arrays, optimiser states, tuples, dicts, lists, scalars) as JSON-ready values."""
    if isinstance(x, tuple) and type(x).__name__ in STATES:
        return {"__state__": type(x).__name__, **{f: encode(v) for f, v in x._asdict().items()}}
    if isinstance(x, tuple):
        return {"__tuple__": [encode(v) for v in x]}
    if isinstance(x, dict):
        return {k: encode(v) for k, v in x.items()}
    if isinstance(x, list):
        return [encode(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if hasattr(x, "shape") and hasattr(x, "dtype"):   # a numpy or jax array
        a = np.asarray(x)
        return {"__array__": a.ravel().tolist(), "dtype": str(a.dtype), "shape": list(a.shape)}
    return x


def decode(x):
    """encode's inverse: arrays back as jax arrays of their dtype."""
    if isinstance(x, list):
        return [decode(v) for v in x]
    if not isinstance(x, dict):
        return x
    if "__array__" in x:
        return jnp.asarray(np.array(x["__array__"], x["dtype"]).reshape(x["shape"]))
    if "__tuple__" in x:
        return tuple(decode(v) for v in x["__tuple__"])
    if "__state__" in x:
        return STATES[x["__state__"]](**{k: decode(v) for k, v in x.items() if k != "__state__"})
    return {k: decode(v) for k, v in x.items()}


def write(path: Path, data) -> None:
    """data as JSON at path, atomically and durably (runfolder.replace_atomically): a reader
    (or a resume after a kill) finds the old file or the new one, never a part."""
    text = json.dumps(encode(data)).encode()
    replace_atomically(path, lambda fh: fh.write(text))


def read(out: Path):
    """The checkpoint in `out` as JSON values (arrays still encoded: decoded once a resumed fit
    has set its precision, `Checkpoint.loop`); None if there is none."""
    path = Path(out) / NAME
    if not path.is_file():
        return None
    try:
        ck = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise CaseError(f"--resume {out}: {path} cannot be read ({e})") from None
    if not isinstance(ck, dict) or ck.get("version") != VERSION:
        raise CaseError(f"--resume {out}: {path} is not a checkpoint of this version of "
                        f"sphjax calibrate (version {VERSION}): start the fit anew")
    return ck


def unfinished(out: Path) -> bool:
    """Does `out` hold the checkpoint of a fit that has not finished (or one that cannot be
    read)?"""
    try:
        return not json.loads((Path(out) / NAME).read_text()).get("complete", False)
    except FileNotFoundError:
        return False
    except (OSError, ValueError, AttributeError):
        return True


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def head(args, cfg) -> dict:
    """What a resume needs besides the fit's own state: the arguments, the case file's text
    (and its absolute path; None for a packaged case) and the --data file's path and hash."""
    case_path = Path(args.case) if args.case is not None else None
    data = Path(args.data)
    return dict(version=VERSION, args=dict(vars(args)),
                case=dict(path=str(case_path.resolve()) if case_path and case_path.is_file()
                          else None, text=cfg["_text"]),
                data=dict(path=str(data.resolve()), sha256=sha256(data)) if data.is_file()
                else dict(path=None, sha256=None))


class Checkpoint:
    """The checkpoint of one fit in its --out folder: `head` (as `head` makes it) and the
    fit's state, `state` (stage, stages, last, start, p_init, jacobian, why, t_all, grown,
    loop), which `save` updates and writes."""

    def __init__(self, out: Path, head: dict, state: dict):
        self.path, self.head, self.state = Path(out) / NAME, head, state

    @classmethod
    def new(cls, out, head, jacobian):
        return cls(out, head, dict(stage=0, stages=[], last=None, start=None, p_init=None,
                                   jacobian=jacobian, why=None, t_all=0.0, grown=[0, []],
                                   loop=None))

    def save(self, **changes):
        self.state.update(changes)
        write(self.path, dict(self.head, complete=False, **self.state))

    def done(self):
        """The fit finished (calibration.json written): the arguments only, marked complete."""
        write(self.path, dict(self.head, complete=True))

    def grown(self, k):
        """The neighbour-list growth to redo on stage k's Fit (none unless saved for it)."""
        stage, kinds = self.state["grown"]
        return list(kinds) if stage == k else []

    def loop(self, k):
        """The loop state to resume stage k's Fit.run from (None: from its start), decoded: under
        precision = "float64" only once jax_enable_x64 is on (else its arrays would be cut to
        float32)."""
        loop = self.state["loop"] if k == self.state["stage"] else None
        return decode(loop) if loop is not None else None

    def position(self, levels):
        """Where the fit stands (goes on), for the log: its stage and iteration."""
        k, loop = self.state["stage"], self.state["loop"]
        if k >= len(levels):
            return f"after its last stage ({len(levels)} done): the results are written"
        at = (f"at iteration {loop['it']}" if loop else "after its global start"
              if self.state["start"] and k == 0 else "at the stage's start")
        return f"from stage {k + 1}/{len(levels)} ({levels[k][0]}), {at}"


# --resume ----------------------------------------------------------------------------------
def flag_name(dest: str) -> str:
    return "CASE" if dest == "case" else "--" + dest.replace("_", "-")


def for_resume(out: Path, given, log):
    """The checkpoint in `out` to resume: (Checkpoint, the fit's arguments as a Namespace, the
    case source to load), or None when its fit is complete (said in the log). One-line
    CaseErrors: another flag given (`given`: their dests), no checkpoint, a finished fit whose
    calibration.json is gone, a case or --data file changed since the checkpoint."""
    if given:
        raise CaseError(f"--resume {out}: {flag_name(given[0])} was given too: a resumed fit "
                        f"goes on with its own arguments (kept in {Path(out) / NAME}); give "
                        f"--resume DIR alone")
    if not Path(out).is_dir():
        raise CaseError(f"--resume {out}: no such directory")
    ck = read(out)
    if ck is None:
        raise CaseError(f"--resume {out}: no checkpoint there ({NAME}): nothing to resume")
    if ck["complete"]:
        if not (Path(out) / "calibration.json").is_file():
            raise CaseError(f"--resume {out}: its fit finished, but its calibration.json is "
                            f"gone: nothing to resume; run the fit anew")
        log(f"{out}: the fit is complete ({Path(out) / 'calibration.json'}): nothing to resume")
        return None
    args = argparse.Namespace(**ck["args"])
    args.out = str(out)   # where it is now, if the folder was moved
    args.data = check_data(out, args.data, ck["data"])
    source = check_case(out, args, ck["case"], log)
    state = {k: v for k, v in ck.items() if k not in ("version", "args", "case", "data",
                                                      "complete")}
    return Checkpoint(out, {k: ck[k] for k in ("version", "args", "case", "data")},
                      state), args, source


def check_data(out, data, saved):
    """The --data to resume with: the file (its absolute path) if unchanged, or the data set."""
    if saved["path"] is None:
        return data
    path = Path(saved["path"])
    if not path.is_file():
        raise CaseError(f"--resume {out}: its --data file {path} is gone: restore it to resume")
    if sha256(path) != saved["sha256"]:
        raise CaseError(f"--resume {out}: its --data file {path} has changed since the "
                        f"checkpoint: restore it to resume, or start a new fit")
    return str(path)


@contextlib.contextmanager
def case_file(text: str):
    """A temporary case file of `text` (case.load reads a path), removed afterwards."""
    fd, tmp = tempfile.mkstemp(prefix="sphjax-case-", suffix=".toml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        yield tmp
    finally:
        Path(tmp).unlink(missing_ok=True)


@contextlib.contextmanager
def case_source(source, saved):
    """`source` (a case name or path), or, where it is None (a resumed fit whose case file is
    gone), a temporary file of the checkpoint's copy of the case: for the fit's case.loads."""
    if source is not None:
        yield source
        return
    with case_file(saved["text"]) as tmp:
        yield tmp


def check_case(out, args, saved, log):
    """The case source to resume with: the case as given (a packaged name or its file, if that
    still reads as it did), or a file of the checkpoint's text where the file is gone. A case
    whose values changed since is refused, naming the first key that differs."""
    source = saved["path"] if saved["path"] is not None else args.case
    if saved["path"] is not None and not Path(source).is_file():
        log(f"note: the case file {source} is gone: the fit goes on with the checkpoint's "
            f"copy of it")
        return None
    try:
        now = case.load(source, list(args.set))
    except CaseError as e:
        raise CaseError(f"--resume {out}: the case {source} no longer loads as it did: {e}; "
                        f"restore it to resume, or start a new fit") from None
    if now["_text"] == saved["text"]:
        return source
    then = case.load_text(saved["text"], list(args.set))
    key = first_difference(then, now)
    if key is not None:
        raise CaseError(f"--resume {out}: the case {source} has changed since the checkpoint: "
                        f"{key} = {now.get(key)!r}, was {then.get(key)!r}; restore it to "
                        f"resume, or start a new fit")
    log(f"note: the case {source} differs from the checkpoint's copy only outside its values "
        f"(comments, layout): the fit goes on")
    return source
