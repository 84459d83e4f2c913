"""Loaders for the reference data shipped in sphjax/data (each folder has a PROVENANCE.md).

Martin & Moyce (1952), n^2 = 2, Table 2 (front) and Table 6 (residual height), as transcribed in
the Ocellaris repository (see data/martin_moyce_1952/PROVENANCE.md).
"""
from __future__ import annotations

from importlib import resources

import numpy as np

from .observe import relative_rms

MM = "martin_moyce_1952"


def _csv(folder: str, name: str) -> np.ndarray:
    path = resources.files("sphjax").joinpath("data", folder, name)
    with path.open() as fh:
        rows = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    return np.loadtxt(rows[1:], delimiter=",", ndmin=2)


MM_TABLE2 = "Table 2, a = 2.25 in (Ocellaris copy)"
MM_FRONT_SERIES = {  # label: (file, a in m); every n^2 = 2 front series shipped (PROVENANCE.md)
    MM_TABLE2: ("mm1952_n2eq2_a2.25in_front_table2.csv", 0.05715),
    "Table 2 (Lethe's copy)": ("mm1952_n2eq2_front_lethe.csv", 0.05715),
    "Fig. 3, a = 2.25 in (PySPH digitisation)": ("mm1952_n2eq2_a2.25in_front_fig3_pysph.csv", 0.05715),
    "Fig. 3, a = 1.125 in (PySPH digitisation)": ("mm1952_n2eq2_a1.125in_front_fig3_pysph.csv", 0.028575),
}


def martin_moyce_front() -> tuple[np.ndarray, np.ndarray]:
    """Table 2: (T, Z) with T = t sqrt(2 g / a), Z = x_front / a."""
    d = _csv(MM, MM_FRONT_SERIES[MM_TABLE2][0])
    return d[:, 0], d[:, 1]


def martin_moyce_front_series() -> dict:
    """{label: (T, Z, a m)} for every n^2 = 2 front series in the data folder."""
    return {k: (*_csv(MM, f).T, a) for k, (f, a) in MM_FRONT_SERIES.items()}


def martin_moyce_height() -> tuple[np.ndarray, np.ndarray]:
    """Table 6: (tau, H) with tau = t sqrt(g / a), H = h / (2 a)."""
    d = _csv(MM, "mm1952_n2eq2_a2.25in_residual_height_table6.csv")
    return d[:, 0], d[:, 1]


MM_START_LAG_T = 0.25
"""The 1952 experiment's start lag, in T = t sqrt(2 g / a): every n^2 = 2 series shipped, for both
column sizes (a = 2.25 in and 1.125 in), trails a converged SPH front by the same dT ~ 0.25
(14 and 10 ms), which no SPH code here reproduces (README "Validation"). One fixed value for
every run; not re-fitted per run."""


def martin_moyce_errors(t, front_x, height, *, a: float, g: float) -> dict:
    """eq. 26 errors of a simulated front x(t) and column height h(t) against Tables 2 and 6.

    front: the validation figure, the simulated front against Table 2 shifted by the fixed start
    lag MM_START_LAG_T, i.e. Z_sim(T - dT) against Z(T); front_raw: the same without the shift;
    height: against Table 6 (no shift). Simulated curves are interpolated linearly to the
    observed times (before T = dT the front is at Z = 1); observed points after the end of the
    simulation are left out (and counted in `n_front`, `n_height`)."""
    T, Z = martin_moyce_front()
    tau, H = martin_moyce_height()
    Ts = np.asarray(t) * np.sqrt(2.0 * g / a)
    taus = np.asarray(t) * np.sqrt(g / a)
    Zs = np.asarray(front_x) / a
    kf, kh = T <= Ts[-1] + 1e-9, tau <= taus[-1] + 1e-9
    hh = np.interp(tau[kh], taus, np.asarray(height) / (2.0 * a))
    _, raw = best_delay(T[kf], Z[kf], Ts, Zs, shifts=np.zeros(1))
    _, lagged = best_delay(T[kf], Z[kf], Ts, Zs, shifts=np.array([MM_START_LAG_T]))
    # Diagnostic only: the delay that would fit this run best (re-fitted per run).
    shift, shifted = best_delay(T[kf], Z[kf], Ts, Zs)
    return dict(front=lagged, front_raw=raw, start_lag_T=MM_START_LAG_T, n_front=int(kf.sum()),
                height=relative_rms(H[kh], hh), n_height=int(kh.sum()),
                front_best_shift_T=shift, front_shifted=shifted)


def best_delay(T, Z, Ts, Zs, shifts=np.linspace(0.0, 1.0, 201)):
    """The delay dT of a simulated curve Zs(Ts) that minimises its eq. 26 error against (T, Z):
    (dT, the error left)."""
    Z = np.asarray(Z, float)
    err = [relative_rms(Z, np.interp(T - s, Ts, Zs)) for s in shifts]
    best = int(np.argmin(err))
    return float(shifts[best]), err[best]


RONDON = "rondon_2011_submerged_collapse"
BIRNBAUM = "birnbaum_2021_suspension_dambreak"
RONDON_LOOSE_PROFILES = {0.66: "rondon2011_loose_profile_t0.66s.csv",
                         1.32: "rondon2011_loose_profile_t1.32s.csv",
                         2.0: "rondon2011_loose_profile_t2s.csv",
                         4.0: "rondon2011_loose_profile_t4s.csv"}


def rondon_loose_front() -> tuple[np.ndarray, np.ndarray]:
    """Rondon et al. (2011), loose column: (t s, front x m from the back wall); the file's cm
    are converted to m."""
    d = _csv(RONDON, "rondon2011_loose_front.csv")
    return d[:, 0], d[:, 1] / 100.0


def rondon_loose_profiles() -> dict:
    """{t s: (x m, y m)} granular surface profiles of the loose column."""
    return {t: tuple(_csv(RONDON, name).T) for t, name in RONDON_LOOSE_PROFILES.items()}


def birnbaum_front(example: str = "MVI_4776", lock_length: float = 0.2):
    """Birnbaum et al. (2021) consistometer: (t s, front x m from the back wall); the file's
    X_pos is measured from the gate, so the lock length L = 0.2 m is added (as the authors'
    EnKF script does)."""
    d = _csv(BIRNBAUM, f"birnbaum_{example}_front_position.csv")
    return d[:, 0], d[:, 1] + lock_length


def front_error(t_obs, x_obs, t_sim, x_sim) -> dict:
    """eq. 26 of a simulated front against observed points up to the end of the simulation."""
    keep = (t_obs <= t_sim[-1] + 1e-9) & (t_obs >= t_sim[0])
    xs = np.interp(t_obs[keep], t_sim, x_sim)
    return dict(error=relative_rms(np.asarray(x_obs[keep]), xs),
                n=int(keep.sum()))


DATASETS = {"rondon_loose": rondon_loose_front, "birnbaum": birnbaum_front}
