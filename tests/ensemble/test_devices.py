"""The devices of one process: `sphjax.distributed.cpu_devices` makes one CPU device per core
unless the user chose a count, and `sphjax ensemble` (one process) runs on them."""
import json
import os
import subprocess
import sys
import textwrap

ROOT = os.path.join(os.path.dirname(__file__), "../..")

DEVICES = textwrap.dedent("""
    import json, os, jax
    from sphjax.distributed import MAX_CPU_DEVICES, cpu_devices
    n = cpu_devices()
    print(json.dumps(dict(set=n, devices=jax.local_device_count(),
                          cores=min(len(os.sched_getaffinity(0)), MAX_CPU_DEVICES))))
""")


def run(code, env):
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def no_choice():
    return {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}


def test_cpu_devices_makes_one_per_core_unless_the_user_chose():
    env = no_choice()
    out = run(DEVICES, env)
    assert out["set"] == out["devices"] == out["cores"]
    chosen = run(DEVICES, dict(env, XLA_FLAGS="--xla_force_host_platform_device_count=3"))
    assert chosen["set"] is None and chosen["devices"] == 3


def test_sphjax_ensemble_runs_on_a_cpu_device_per_core(tmp_path):
    cores = run(DEVICES, no_choice())["cores"]
    res = subprocess.run([sys.executable, "-m", "sphjax_cli", "ensemble", "still_tank", "--vary",
                          "eps_xsph=0.1,0.3,0.5", "--set", "dp=0.05", "--set", "t_end=0.05",
                          "--quiet", "--out", str(tmp_path / "ens")], env=no_choice(),
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"{cores} device(s) in 1 process(es)" in res.stderr, res.stderr
    assert (tmp_path / "ens" / "ensemble.h5").stat().st_size > 0
