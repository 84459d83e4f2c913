"""What crash-safe output costs a run: the time of each frame's write to run.h5 (SWMR, flushed
field by field) and of its carry to resume.npz (written whole, fsync'd, renamed), against the
run's steps. Runs `sphjax run CASE` in process with both timed.

    python benchmarks/output_cost.py [CASE] [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from sphjax import case, checkpoint, io
from sphjax.cli import run_case


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("case", nargs="?", default="lab_gate")
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args()
    spent = {"write": [], "carry": []}
    write, save = io.RunWriter.write, checkpoint.save

    def timed_write(self, *a, **kw):
        t0 = time.perf_counter()
        write(self, *a, **kw)
        spent["write"].append(time.perf_counter() - t0)

    def timed_save(*a, **kw):
        t0 = time.perf_counter()
        save(*a, **kw)
        spent["carry"].append(time.perf_counter() - t0)

    io.RunWriter.write, checkpoint.save = timed_write, timed_save
    cfg = case.load(args.case, args.set)
    with tempfile.TemporaryDirectory() as out:
        summary = run_case(cfg, Path(out), progress=False)
        h5 = (Path(out) / "run.h5").stat().st_size
    frames = len(spent["write"])
    total = summary["wall_s"]
    print(f"{cfg['name']}: {summary['n_total']} particles, {frames} frames, "
          f"{summary['steps']} steps in {total:.2f} s; run.h5 {h5 / 1e6:.2f} MB")
    for what, ts in spent.items():
        print(f"  {what:5s}: {1e3 * sum(ts) / len(ts):6.2f} ms a frame, {sum(ts):.2f} s in all "
              f"= {100 * sum(ts) / total:.1f} % of the run's wall time")


if __name__ == "__main__":
    main()
