"""`resume.npz`: what a run needs to go on from its last complete frame, bit for bit.

run.h5 keeps the frames as float32 and without the solver's own carry, so a resume cannot
start from it alone: the velocity Verlet state carries its last rates (State.rates), and the
neighbour list its reference positions (jax-md rebuilds it only once a particle has moved skin/2
from them), its capacity and its sub-lists. A resume that rebuilt the list at the frame's
positions would rebuild it at other steps than the uninterrupted run, and the pair sums, taken
in another order, would differ in their last bits. So after every complete frame the run's
whole carry is saved here, at the run's precision: the State, the list's arrays and sizes, the
exclusions so far and the counters of the summary. The file is replaced whole
(runfolder.replace_atomically): a kill leaves the previous frame's, never half of one.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .io import OutputError
from .jaxmd import partition
from .runfolder import replace_atomically
from .state import State

NAME = "resume.npz"
STATE_FIELDS = ("position", "velocity", "density", "time", "active")
LIST_ARRAYS = ("idx", "reference_position", "wall_rows", "wall_idx", "wet_rows", "wet_idx")
EXCLUSION_KEYS = ("particle", "time", "x", "y", "speed", "rho_ratio")


def save(out: Path, frame: int, state: State, nbrs, *, exclusions=(), counters=None,
         name: str = NAME) -> None:
    """The carry after frame `frame` (state and list of a run, or of an ensemble's batch:
    leading member axis), the exclusion records so far and `counters` (numbers). A failed
    write (a full disk) is an io.OutputError, and the carry of the frame before stays."""
    data = {"frame": np.asarray(frame)}
    for f in STATE_FIELDS:
        if getattr(state, f) is not None:
            data["state_" + f] = np.asarray(getattr(state, f))
    for i, r in enumerate(state.rates or ()):
        data[f"rate_{i}"] = np.asarray(r)
    for f in LIST_ARRAYS:
        if getattr(nbrs, f, None) is not None:
            data["list_" + f] = np.asarray(getattr(nbrs, f))
    data["list_error"] = np.asarray(nbrs.error.code)
    data["list_sizes"] = np.array([nbrs.cell_list_capacity or -1, nbrs.max_occupancy])
    data["exclusions"] = np.array([[r[c] for c in EXCLUSION_KEYS] for r in exclusions],
                                  np.float64).reshape(-1, len(EXCLUSION_KEYS))
    data["exclusion_phases"] = np.array([r["phase"] for r in exclusions], dtype="U16")
    for k, v in (counters or {}).items():
        data["count_" + k] = np.asarray(v)
    try:
        replace_atomically(out / name, lambda fh: np.savez(fh, **data))
    except OSError as e:
        raise OutputError(f"writing {out / name} after frame {frame} failed: {e}") from None


def load(out: Path, template, name: str = NAME) -> dict:
    """The saved carry: frame, state (State of jax arrays), nbrs (the list, its static fields
    taken from `template`, a list of the same search: a fresh allocation), exclusions (the
    records, as rollout.simulate keeps them) and counters."""
    with np.load(out / name) as z:
        d = {k: z[k] for k in z.files}
    get = lambda k: jnp.asarray(d[k]) if k in d else None  # noqa: E731
    n_rates = sum(k.startswith("rate_") for k in d)
    rates = tuple(jnp.asarray(d[f"rate_{i}"]) for i in range(n_rates)) if n_rates else None
    state = State(**{f: get("state_" + f) for f in STATE_FIELDS}, rates=rates)
    cap, occupancy = (int(v) for v in d["list_sizes"])
    fields = {f: get("list_" + f) for f in LIST_ARRAYS
              if f in {x.name for x in dataclasses.fields(template)}}
    nbrs = dataclasses.replace(
        template, **fields, error=partition.PartitionError(jnp.asarray(d["list_error"])),
        cell_list_capacity=None if cap < 0 else cap, max_occupancy=occupancy)
    exclusions = [dict(zip(EXCLUSION_KEYS, (int(row[0]), *map(float, row[1:]))), phase=str(ph))
                  for row, ph in zip(d["exclusions"], d["exclusion_phases"])]
    counters = {k[6:]: d[k].item() for k in d if k.startswith("count_")}
    return dict(frame=int(d["frame"]), state=state, nbrs=nbrs, exclusions=exclusions,
                counters=counters)


def frame_of(out: Path, name: str = NAME):
    """The frame of the carry saved in `out` (None: none saved)."""
    path = out / name
    if not path.is_file():
        return None
    with np.load(path) as z:
        return int(z["frame"])
