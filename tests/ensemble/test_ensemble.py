"""Ensembles: each member equals its single run; the sharded ensemble on 2 (fake) CPU devices
equals the unsharded one and is really laid out over both devices."""
import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np

from sphjax import ensemble, rollout
from sphjax.case import CaseError

CASE = "cases/lab_gate.toml"
COARSE = ["dp=0.025", "t_end=0.06"]


def test_each_member_equals_its_single_run():
    cfgs, keys, grid = ensemble.members(CASE, COARSE, [ensemble.parse_vary("gate.speed=0.3,1.5")])
    scene, particles, params = ensemble.batch(cfgs)
    out = ensemble.simulate_ensemble(scene, particles, params, progress=False)
    for m in range(2):
        single = rollout.simulate(scene, particles, jax.tree.map(lambda x: x[m], params),
                                  progress=False)["final_state"]
        np.testing.assert_allclose(np.asarray(out["final_states"].position[m]),
                                   np.asarray(single.position), rtol=0, atol=2e-5)
        np.testing.assert_allclose(np.asarray(out["final_states"].density[m]),
                                   np.asarray(single.density), rtol=2e-5)
    # the two gate speeds really differ in outcome (the gate rows moved differently)
    assert not np.allclose(out["final_states"].position[0], out["final_states"].position[1])


def test_a_sublist_overflow_in_an_ensemble_keeps_k_and_a_member_its_single_run(x64):
    """The coarse dam break spreads over its floor: near t = 0.55 s the wall rows outgrow their
    sub-list (K is enough). The batch grows only the sub-lists (here past their share of the
    rows, so it drops them) and redoes the chunk; a member still equals its single run (float64:
    over 0.6 s float32 round-off grows to mm)."""
    cfgs, _, _ = ensemble.members("cases/dam_break.toml",
                                  ["dp=0.05", "t_end=0.6", "output_interval=0.15", "c0=35",
                                   'precision="float64"'],
                                  [ensemble.parse_vary("eps_xsph=0.3,0.5")])
    scene, particles, params = ensemble.batch(cfgs)
    out = ensemble.simulate_ensemble(scene, particles, params, progress=False)
    single = rollout.simulate(scene, particles, jax.tree.map(lambda x: x[1], params),
                              progress=False)
    assert out["reallocations"] >= 1 and single["reallocations"] >= 1
    assert out["neighbor_capacity"] == single["neighbor_capacity"] == 32  # only sub-lists grew
    np.testing.assert_allclose(np.asarray(out["final_states"].position[1]),
                               np.asarray(single["final_state"].position), rtol=0, atol=1e-8)


def test_vary_parsing_and_refusals():
    assert ensemble.parse_vary("gate.speed=0.2:1.2:6")[1] == list(np.linspace(0.2, 1.2, 6))
    assert np.allclose(ensemble.parse_vary("sediment.mu_B=log:1e-3:1e-1:3")[1], [1e-3, 1e-2, 1e-1])
    for bad in ("dp=0.01,0.02", "gate.speed=1:2", "gate.speed=log:0:1:3", "gate.speed"):
        try:
            ensemble.parse_vary(bad)
        except CaseError:
            continue
        raise AssertionError(bad)
    cfgs, _, _ = ensemble.members(CASE, COARSE, [("c0", [35.0, 70.0])])
    try:
        ensemble.batch(cfgs)  # c0 changes the time step: refused
    except CaseError as e:
        assert "change the compiled scene" in str(e)
    else:
        raise AssertionError("c0 variation accepted")


SHARDED = textwrap.dedent("""
    import json, jax, numpy as np
    from sphjax import ensemble
    cfgs, keys, grid = ensemble.members("cases/lab_gate.toml", ["dp=0.025", "t_end=0.04"],
                                        [ensemble.parse_vary("gate.speed=0.3,0.6,0.9,1.5")])
    scene, particles, params = ensemble.batch(cfgs)
    two = ensemble.simulate_ensemble(scene, particles, params, progress=False)
    one = ensemble.simulate_ensemble(scene, particles, params, progress=False,
                                     mesh=jax.sharding.Mesh(np.array(jax.devices()[:1]), ("ensemble",)))
    on_devices = two["sharded_states"].position
    print(json.dumps(dict(
        devices=jax.device_count(), mesh=two["devices"],
        device_set=len(on_devices.sharding.device_set),
        shard_rows=sorted(s.data.shape[0] for s in on_devices.addressable_shards),
        max_diff=float(np.max(np.abs(two["final_states"].position
                                     - one["final_states"].position))))))
""")


def test_sharded_over_two_cpu_devices_equals_unsharded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    res = subprocess.run([sys.executable, "-c", SHARDED], env=env, capture_output=True,
                         text=True, timeout=600, cwd=os.path.join(os.path.dirname(__file__), "../.."))
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["devices"] == 2 and out["mesh"] == 2 and out["device_set"] == 2
    assert out["shard_rows"] == [2, 2]  # 4 members, 2 on each device
    assert out["max_diff"] < 2e-5
