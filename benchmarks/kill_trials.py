"""Why run.h5 is written in SWMR mode: a writer of frames like io.RunWriter's (fields
appended one by one, /time last, flushed each frame) is killed with SIGKILL at random moments,
plain HDF5 against SWMR, and each file is checked: does it open, and is its last frame (by
/time) whole?

    python benchmarks/kill_trials.py [--trials 60] [--particles 20000]
"""
from __future__ import annotations

import argparse
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

WRITER = """
import sys, h5py, numpy as np
mode, path, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
f = h5py.File(path, "w", **(dict(libver="latest") if mode == "swmr" else {}))
f.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(64,))
names = dict(position=2, velocity=2, density=0, pressure=0)
for name, dim in names.items():
    shape = (0, n, dim) if dim else (0, n)
    f.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:], dtype="f4",
                     chunks=(1,) + shape[1:])
if mode == "swmr":
    f.swmr_mode = True
f.flush()
print("ready", flush=True)
for k in range(10**6):
    for name in [*names, "time"]:
        ds = f[name]
        ds.resize((k + 1,) + ds.shape[1:])
        ds[k] = k
        if mode == "swmr":
            ds.flush()
    f.flush()
"""


def check(path: Path) -> str:
    """'ok', 'inconsistent' (the frame /time counts last is not whole) or 'unreadable'."""
    try:
        try:
            f = h5py.File(path, "r")
        except OSError:
            f = h5py.File(path, "r", swmr=True)
        with f:
            k = f["time"].shape[0]
            whole = np.array_equal(f["time"][()], np.arange(k)) and all(
                f[n].shape[0] >= k and (k == 0 or np.all(f[n][k - 1] == k - 1))
                for n in ("position", "velocity", "density", "pressure"))
            return "ok" if whole else "inconsistent"
    except Exception:  # noqa: BLE001 - any failure to read is the finding
        return "unreadable"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--particles", type=int, default=20000)
    args = ap.parse_args()
    rng = random.Random(0)
    print("| mode | trials | ok | inconsistent | unreadable |\n|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("plain", "swmr"):
            seen = {"ok": 0, "inconsistent": 0, "unreadable": 0}
            for t in range(args.trials):
                path = Path(tmp) / f"{mode}{t}.h5"
                p = subprocess.Popen([sys.executable, "-c", WRITER, mode, str(path),
                                      str(args.particles)], stdout=subprocess.PIPE)
                p.stdout.readline()
                time.sleep(rng.uniform(0.05, 1.0))
                p.kill()
                p.wait()
                seen[check(path)] += 1
                path.unlink()
            print(f"| {mode} | {args.trials} | {seen['ok']} | {seen['inconsistent']} | "
                  f"{seen['unreadable']} |")


if __name__ == "__main__":
    main()
