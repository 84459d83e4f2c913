"""Stress tests (coarse, bounded for CI; longer versions: benchmarks/). Each setting either runs
stably to the end or stops with a clear message: never NaN silently, never a hang."""
import numpy as np
import pytest

from sphjax import case, observe, rollout
from sphjax.case import CaseError

LAB = ["dp=0.025", "t_end=0.06", "output_interval=0.02"]


def _run(name, overrides):
    cfg = case.load(name, overrides)
    scene, particles, params = case.build(cfg)
    out = rollout.simulate(scene, particles, params, progress=False)
    pos = np.asarray(out["final_state"].position)
    assert np.all(np.isfinite(pos))
    return scene, particles, out


def test_still_tank_20_seconds_no_drift_no_blowup():
    scene, particles, out = _run("still_tank", ["dp=0.05", "t_end=20", "output_interval=0.5"])
    nf = scene.n_fluid
    st = out["final_state"]
    pos = np.asarray(st.position[:nf])
    assert pos[:, 0].min() > 0 and pos[:, 0].max() < 0.5 and pos[:, 1].min() > 0
    assert abs(pos[:, 1].max() - (0.5 - scene.dp / 2)) < scene.dp  # free surface stays put
    # no blow-up: E_k stays below 1e-3 of M g H (a mean speed of ~0.1 m/s) at 10 particles
    # across (measured 0.18 J/m at t = 20 s; the 2 s test at dp = 0.025 holds 1e-4)
    ek = float(observe.kinetic_energy(st.velocity[:nf], particles.mass[:nf]))
    assert ek < 1e-3 * 250 * 9.81 * 0.5


@pytest.mark.parametrize("overrides", [
    ["sediment.rho0=2650"],                                   # quartz sand, ratio 2.65
    ["sediment.tau_B=0.01"], ["sediment.tau_B=1000"],          # yield stress over 5 decades
    ["sediment.mu_B=0.001"], ["sediment.mu_B=0.1"],            # mu_B over 4 decades
    ["sediment.mu_B=10", "sediment.mu_max=200"],
    ["sediment.mu_max=400"],                                   # viscous limit ~ acoustic step
    ["gate.speed=0.05"], ["gate.speed=5.0"],                   # slow and fast gates
    ["cfl=0.5"],
], ids=lambda o: ",".join(o))
def test_lab_case_settings_run_stably(overrides):
    scene, particles, out = _run("lab_gate", LAB + overrides)
    assert out["steps"] == scene.n_frames * scene.steps_per_frame


def test_viscous_cap_past_the_limit_is_refused():
    with pytest.raises(CaseError, match=r"sediment.mu_max = 1e\+06: the viscous limit"):
        case.build(case.load("lab_gate", LAB + ["sediment.mu_max=1e6"]))


def test_zero_yield_stress_is_refused_with_the_allowed_range():
    with pytest.raises(CaseError, match="sediment.tau_B = 0: expected a positive number"):
        case.load("lab_gate", LAB + ["sediment.tau_B=0"])


@pytest.mark.parametrize("cfl", [2.0, 4.0])
def test_time_step_past_the_stable_limit_stops_with_a_message(cfl):
    with pytest.raises(rollout.Unstable, match=r"unstable at step \d+ \(t = .* s\): particle \d+"):
        _run("lab_gate", ["dp=0.025", "t_end=0.3", f"cfl={cfl}"])
