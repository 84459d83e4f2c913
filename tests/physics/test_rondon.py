"""The Rondon et al. (2011) loose column scored against its data (eq. 26 over the front and the
profile at 0.66 s, the first 0.7 s): the case ships velocity Verlet because the paper's
predictor-corrector gives the same errors (BENCHMARKS.md, "Rondon, spinewine and the two-phase
tank on velocity Verlet"), so the two must agree, and the fitted rheology must fit better than
the case's hand-picked one."""
import numpy as np

from calibrate import observations
from calibrate.fit import Fit
from sphjax import case

SETS = ["dp=0.006", "t_end=0.7", "sediment.mu_max=100"]
FITTED = [0.0100, 120.0]   # the plain command's fit at dp 0.006 (README, "Calibration against data")


def eq26(integrator, values=None):
    cfg = case.load("rondon_loose", SETS + [f'integrator="{integrator}"'])
    obs = observations.from_dataset("rondon_loose", t_end=cfg["t_end"])
    names = ["sediment.mu_B", "sediment.tau_B"]
    fit = Fit(cfg, obs, names, bounds=[[1e-3, 0.5], [1.0, 500.0]])
    values = [cfg[n] for n in names] if values is None else values
    r, (_, aux) = fit._res(np.asarray(fit.to_z(values)))   # grows the list if it runs out
    assert not np.any(np.asarray(aux["unstable"]))
    return fit.error(np.asarray(r))


def test_shipped_scheme_is_verlet():
    assert case.load("rondon_loose", [])["integrator"] == "verlet"


def test_verlet_scores_the_collapse_as_the_papers_scheme():
    verlet, paper = eq26("verlet", FITTED), eq26("predictor_corrector", FITTED)
    hand = eq26("verlet")   # the case's hand-picked mu_B 0.05, tau_B 5
    print(f"eq. 26 at mu_B, tau_B = {FITTED}: verlet {verlet:.4f}, predictor-corrector "
          f"{paper:.4f}; hand-picked (verlet) {hand:.4f}")
    # the collapse is chaotic at the particle scale: float32 reduction order alone moves eq. 26
    # by ~0.01 here (README, "Calibration")
    assert abs(verlet - paper) <= 0.02
    assert verlet < 0.5 * hand
