"""How far a simulated dam-break front leads each Martin & Moyce (1952) n^2 = 2 series, and
whether the lag is a fixed time (a release of fixed duration) or a fixed dimensionless time.

    sphjax run dam_break --out runs/dam_break
    python benchmarks/martin_moyce_delay.py runs/dam_break

For each series: eq. 26 of the front as simulated, the constant delay dT (in T = t sqrt(2 g / a))
that minimises it, the error left, and that delay in seconds at the experiment's column width a.
A release of fixed duration would give delays equal in seconds; a lag equal in dT scales with
sqrt(a / g). Prints a Markdown table; asserts nothing.
"""
import argparse
from pathlib import Path

import h5py
import numpy as np

from sphjax import data

G = 9.81


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--a", type=float, default=1.0, help="the simulated column width, m")
    a = ap.parse_args()
    with h5py.File(a.run_dir / "run.h5", "r") as f:
        nf, dp = int(f.attrs["n_fluid"]), float(f.attrs["dp"])
        t, x = f["time"][:], f["position"][:, :nf, 0].max(axis=1) + 0.5 * dp
    Ts, Zs = t * np.sqrt(2 * G / a.a), x / a.a
    print("| series | points | eq. 26 | best delay dT | eq. 26 after it | delay at the experiment's a |")
    print("|---|---|---|---|---|---|")
    for label, (T, Z, a_exp) in data.martin_moyce_front_series().items():
        # points inside the run; a series' own (T, Z) = (0, 1) (Lethe's) is no measurement of
        # the front, its residual zero by construction, so it is left out
        k = (T <= Ts[-1]) & (T >= Ts[0]) & ~((T == 0) & (Z == 1))
        _, raw = data.best_delay(T[k], Z[k], Ts, Zs, shifts=np.zeros(1))
        dT, err = data.best_delay(T[k], Z[k], Ts, Zs, shifts=np.linspace(0.0, 1.0, 401))
        print(f"| {label} | {k.sum()} | {100 * raw:.1f} % | {dT:.3f} | "
              f"{100 * err:.1f} % | {1e3 * dT / np.sqrt(2 * G / a_exp):.1f} ms |")


if __name__ == "__main__":
    main()
