"""The progress line of a run or an ensemble: simulated time, frame, steps/s over recent frames
that ran compiled programs only, and the ETA."""
from __future__ import annotations

import collections
import time as _time


class Rate:
    """Steps/s over the last `window` frames that ran compiled programs only. The first frame
    compiles, and a frame whose neighbour list was reallocated runs its chunk twice and
    recompiles it: counted in, the lab case at gate.speed = 60 showed 47 steps/s after its
    overflow at frame 4, for ~900. A larger list also makes every later step dearer (the same
    run: ~920 steps/s before, 400-480 after), which a rate over the whole run is slow to see."""

    def __init__(self, scene, window=5):
        self.steps_per_frame = scene.steps_per_frame
        self.recent = collections.deque(maxlen=window)  # seconds of recent uncompiled frames

    def add(self, k, seconds, *, recompiled=False):
        if k > 1 and not recompiled:
            self.recent.append(seconds)

    @property
    def steps_per_s(self):
        seconds = sum(self.recent)
        return len(self.recent) * self.steps_per_frame / seconds if seconds > 0 else None


def show_progress(scene, k, rate: Rate, t_start, stream, *, excluded=0, members=0, first=1):
    """One \\r-rewritten line: simulated time, frame, steps/s and ETA (`rate`). Until a frame
    has run without compiling there is no rate: the line says "compiling" (with the time so
    far) instead of a NaN rate. members: an ensemble's."""
    t_sim = k * scene.steps_per_frame * scene.dt
    t_end = scene.n_frames * scene.steps_per_frame * scene.dt
    steps_per_s = rate.steps_per_s
    if steps_per_s:
        eta = (scene.n_frames - k) * scene.steps_per_frame / steps_per_s
        speed = f"{steps_per_s:,.0f} steps/s  ETA {eta:,.0f} s"
    else:
        what = "compiling + first frame" if k == first else "recompiled after a reallocation"
        speed = f"{what}: {_time.perf_counter() - t_start:.1f} s"
    line = f"t = {t_sim:.3f}/{t_end:.3f} s  frame {k}/{scene.n_frames}  {speed}"
    if members:
        line += f"  {members} members"
    if excluded:
        line += f"  excluded {excluded}"
    print(f"\r{line:<72}", end="", file=stream, flush=True)
