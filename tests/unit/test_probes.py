"""Probes ([[probes]], sphjax/probes.py): a still tank reads its depth and rho g (H - y); bad
tables give one-line errors; the samples are differentiable."""
import tomllib
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import case, probes, rollout
from sphjax.physics import eos

H, RHO, G = 0.5, 1000.0, 9.81
STILL = [dict(name="level_mid", kind="water_level", x=0.25),
         dict(name="level_wall", kind="water_level", x=0.0),
         dict(name="p_mid", kind="pressure", x=0.25, y=0.1),
         dict(name="p_corner", kind="pressure", x=0.5, y=0.003),   # below the first row
         dict(name="v_mid", kind="velocity", x=0.25, y=0.25)]
WIDE = dict(name="p_corner_wide", kind="pressure", x=0.5, y=0.003, smoothing=2.0)  # support 4h
SIZED = dict(name="p_corner_sized", kind="pressure", x=0.5, y=0.003, radius=0.1)  # support 0.1 m


def _raw(name="still_tank"):
    return tomllib.loads(resources.files("sphjax").joinpath("cases", f"{name}.toml").read_text())


def _cfg(probe_list, *overrides, **top):
    raw = case.apply_overrides(_raw(), list(overrides))
    raw.update(top, probes=probe_list)
    return case.validate(raw)


def test_still_tank_reads_depth_and_hydrostatic_pressure():
    """0.5 m of still water, dp 0.025, 0.3 s, sampled every k-th step:
    - at t = 0 (hydrostatic densities) each pressure sensor reads rho g (H - y) within 0.5 %,
      also 3 mm above the floor in the corner, 9.5 mm below the first row's centres (a bare
      Shepard average reads 2.6 % low there: rho g times the particles' mean height, ~0.4 h),
      and so do a sensor read with twice the kernel's smoothing length (support 4h) and one of
      a fixed size (support radius 0.1 m, ~3h here);
    - over the last 0.2 s each level gauge is within 2 % of the depth (also the one on the
      wall), each sensor within 5 % of rho g (H - y): the solver's own still-tank pressure
      swings 1.00-1.07 rho g (H - y) with a 0.2 s period at this dp (measured; the physics test
      allows 5 % too), and the sensor follows the particles: within 1 % of the hydrostatically
      carried pressures of the particles within 1.2 dp at the end;
    - the velocity probe stays below 2 cm/s."""
    cfg = _cfg(STILL + [WIDE, SIZED], "dp=0.025", "t_end=0.3", "output_interval=0.1", probe_interval=0.002)
    scene, particles, params = case.build(cfg)
    got_t, got, last = [], [], []
    kw = probes.recorder(cfg, particles, dt=scene.dt,
                         write=lambda t, s: (got_t.append(t), got.append(s)))
    rollout.simulate(scene, particles, params, progress=False, on_frame=lambda k, s: last.append(s),
                     **kw)
    t = np.concatenate(got_t)
    series = {n: np.concatenate([s[n] for s in got]) for n in got[0]}
    k = probes.every(0.002, scene.dt)
    assert t[0] == 0.0 and k > 1
    np.testing.assert_allclose(np.diff(t), k * scene.dt, rtol=1e-6)   # every k-th step
    late = t > 0.1 - 1e-9
    for n in ("level_mid", "level_wall"):
        assert abs(series[n][late].mean() - H) < 0.02 * H, (n, series[n][late].mean())
    for n, y in (("p_mid", 0.1), ("p_corner", 0.003), ("p_corner_wide", 0.003),
                 ("p_corner_sized", 0.003)):
        exact = RHO * G * (H - y)
        assert abs(series[n][0] - exact) < 0.005 * exact, (n, series[n][0], exact)
        assert abs(series[n][late].mean() - exact) < 0.05 * exact, (n, series[n][late].mean(), exact)
    nf, end = scene.n_fluid, last[-1]
    pos, rho = np.asarray(end.position[:nf]), np.asarray(end.density[:nf])
    p = eos.pressure(rho, particles.rho0[:nf], cfg["c0"]) + rho * G * (pos[:, 1] - 0.1)
    near = np.linalg.norm(pos - [0.25, 0.1], axis=1) < 1.2 * scene.dp
    assert abs(series["p_mid"][-1] / p[near].mean() - 1) < 0.01, (series["p_mid"][-1], p[near].mean())
    assert np.max(np.linalg.norm(series["v_mid"], axis=-1)) < 0.02


def test_point_without_fluid_reads_zero_and_samples_are_differentiable():
    cfg = _cfg(STILL + [dict(name="p_air", kind="pressure", x=0.25, y=0.65)], "dp=0.05")
    scene, particles, params = case.build(cfg)
    sample = probes.make_probes(cfg, particles)
    state = rollout.initial_state(scene, particles)
    out = jax.jit(sample)(state, params)
    assert float(out["p_air"]) == 0.0 and out["v_mid"].shape == (2,)
    total = lambda pos: sum(jnp.sum(v) for v in sample(state.replace(position=pos), params).values())
    g = jax.jit(jax.grad(total))(state.position)
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.abs(g).max()) > 0


def test_sensor_radius_is_metres_at_every_dp():
    """radius (m) reads with smoothing length radius / 2 at any dp: at dp 0.05 a radius of 4h
    is the smoothing-2 reading to round-off; at dp 0.025 the same radius is smoothing 4, and
    the smoothing-2 reading differs from it (a sensor tied to h shrinks with dp)."""
    r = 4 * case.h_of(_cfg(STILL, "dp=0.05"))
    def read(dp, extra):
        cfg = _cfg(STILL + extra, f"dp={dp}")
        scene, particles, params = case.build(cfg)
        state = rollout.initial_state(scene, particles)
        state = state.replace(density=state.density * (1 + 0.01 * jnp.sin(40 * state.position[:, 0])))
        out = probes.make_probes(cfg, particles)(state, params)
        return {k: float(v) for k, v in out.items() if k.startswith("p_w")}
    wide = dict(kind="pressure", x=0.25, y=0.2)
    a = read(0.05, [dict(name="p_wide", smoothing=2.0, **wide), dict(name="p_wsized", radius=r, **wide)])
    assert abs(a["p_wide"] - a["p_wsized"]) < 1e-5 * abs(a["p_wide"]), a
    b = read(0.025, [dict(name="p_wide", smoothing=2.0, **wide), dict(name="p_wsized", radius=r, **wide),
                     dict(name="p_wfour", smoothing=4.0, **wide)])
    assert abs(b["p_wfour"] - b["p_wsized"]) < 1e-5 * abs(b["p_wfour"]), b
    assert abs(b["p_wide"] - b["p_wsized"]) > 1e-3 * abs(b["p_wide"]), b


def test_keep_every_kth_step():
    dt = 0.1
    t = dt * np.arange(0, 10)
    kept_t, kept = probes.keep(t, {"a": np.arange(10.0)}, dt=dt, every=3)
    np.testing.assert_allclose(kept_t, [0.0, 0.3, 0.6, 0.9])
    np.testing.assert_array_equal(kept["a"], [0, 3, 6, 9])
    assert probes.every(0.0, 1e-4) == 1 and probes.every(1e-3, 3e-4) == 3


def test_columns_and_flat():
    specs = _cfg(STILL, "dp=0.05")["probes"]
    assert probes.columns(specs) == ["level_mid", "level_wall", "p_mid", "p_corner",
                                     "v_mid_u", "v_mid_v"]
    s = {p["name"]: np.ones((4, 2) if p["kind"] == "velocity" else 4) for p in specs}
    assert probes.flat(s, specs, np).shape == (4, 6)


@pytest.mark.parametrize("entry, message", [
    (dict(name="a", kind="foo", x=0.1),
     "probes.0.kind = 'foo': expected one of 'water_level', 'sediment_level', 'pressure', 'velocity'"),
    (dict(kind="pressure", x=0.1, y=0.1), "probes.0.name: missing; it is required (a string)"),
    (dict(name="a", x=0.1), "probes.0.kind: missing; it is required (one of water_level,"),
    (dict(name="a", kind="water_level"), "probes.0.x: missing; it is required (a number >= 0)"),
    (dict(name="a", kind="pressure", x=0.1), "probes.0.y: missing; a pressure probe is a point"),
    (dict(name="a", kind="water_level", x=0.1, y=0.2),
     "probes.0.y = 0.2: a water_level gauge reads a whole column at x; give x only"),
    (dict(name="a", kind="water_level", x=0.1, smoothing=2.0),
     "probes.0.smoothing = 2.0: a water_level gauge reads a whole column at x; give x only"),
    (dict(name="a", kind="pressure", x=0.1, y=0.1, smoothing=0.0),
     "probes.0.smoothing = 0.0: expected a positive number"),
    (dict(name="a", kind="water_level", x=0.1, radius=0.05),
     "probes.0.radius = 0.05: a water_level gauge reads a whole column at x; give x only"),
    (dict(name="a", kind="pressure", x=0.1, y=0.1, smoothing=2.0, radius=0.05),
     "probes.0.radius = 0.05: give smoothing (in units of the case's h) or radius (m), not both"),
    (dict(name="a", kind="velocity", x=0.1, y=0.1, radius=-1.0),
     "probes.0.radius = -1.0: expected a positive number"),
    (dict(name="a", kind="water_level", x=0.8), "probes.0.x = 0.8: outside the tank (0..0.5 m)"),
    (dict(name="a", kind="velocity", x=0.1, y=0.9), "probes.0.y = 0.9: outside the tank (0..0.7 m)"),
    (dict(name="a", kind="water_level", x=-0.1), "probes.0.x = -0.1: expected a number >= 0"),
    (dict(name="a b", kind="water_level", x=0.1), "probes.0.name = 'a b': expected letters, digits"),
    (dict(name="time", kind="water_level", x=0.1), "probes.0.name = 'time': expected letters"),
    (dict(name="a", kind="water_level", xx=0.1), "probes.0.xx = 0.1: unknown key (did you mean 'x'?)"),
    (dict(name="a", kind="sediment_level", x=0.1),
     "probes.0.kind = 'sediment_level': the case has no sediment block"),
    ("H1", "probes.0 = 'H1': expected a table"),
])
def test_bad_probe_one_line_error(entry, message):
    with pytest.raises(case.CaseError) as e:
        _cfg([entry])
    assert str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)


def test_duplicate_name_and_bad_interval():
    with pytest.raises(case.CaseError, match=r"^probes.1.name = 'a': used by an earlier probe"):
        _cfg([dict(name="a", kind="water_level", x=0.1), dict(name="a", kind="water_level", x=0.2)])
    with pytest.raises(case.CaseError, match=r"^probe_interval = -1: expected a number >= 0$"):
        _cfg([], probe_interval=-1)
    with pytest.raises(case.CaseError, match=r"^probes = 3: expected \[\[probes\]\] tables$"):
        _cfg(3)


def test_point_probes_ignore_an_excluded_particle_in_their_support():
    """A parked (excluded) particle next to a wide sensor changes none of its readings."""
    cfg = _cfg([dict(name="p_top", kind="pressure", x=0.25, y=0.5, radius=0.2),
                dict(name="v_top", kind="velocity", x=0.25, y=0.5, radius=0.2)],
               "dp=0.05", "stop_after_excluded=0.1")
    scene, particles, params = case.build(cfg)
    sample = probes.make_probes(cfg, particles)
    state = rollout.initial_state(scene, particles)
    assert state.active is not None
    before = sample(state, params)
    i = 0  # parked right at the sensors, moving fast, at twice rho0: read if not masked
    state = state.replace(position=state.position.at[i].set(jnp.array([0.25, 0.52])),
                          velocity=state.velocity.at[i].set(jnp.array([5.0, 5.0])),
                          density=state.density.at[i].multiply(2.0),
                          active=state.active.at[i].set(False))
    after = sample(state, params)
    # particle 0 left its place in the tank: the readings change by at most its own share
    # there; nothing from the parked copy (|v| 5 m/s, 2 rho0 would move them by far more)
    assert abs(float(after["p_top"]) - float(before["p_top"])) < 0.05 * RHO * G * 0.2
    assert float(jnp.max(jnp.abs(after["v_top"]))) < 1e-3
