"""The commands' persistent compilation cache (sphjax/compile_cache.py): a second process running
the same case compiles nothing and gives the same numbers; SPHJAX_CACHE=off and a user's own
JAX cache directory are respected. Each run is a process of its own (JAX reads the cache setting
once), without the suite's shared cache (tests/conftest.py)."""
import json
import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np

from sphjax.compile_cache import machine_key, prune

ROOT = os.path.join(os.path.dirname(__file__), "../..")

RUN = textwrap.dedent("""
    import collections, json, sys
    import jax
    events = collections.Counter()
    jax.monitoring.register_event_listener(lambda name, **kw: events.update([name]))
    import sphjax_cli
    rc = sphjax_cli.main(["run", "still_tank", "--set", "dp=0.05", "--set", "t_end=0.1",
                          "--quiet", "--out", sys.argv[1]])
    print(json.dumps(dict(rc=rc, dir=jax.config.jax_compilation_cache_dir,
                          hits=events["/jax/compilation_cache/cache_hits"],
                          misses=events["/jax/compilation_cache/cache_misses"])))
""")


def run(out, **env):
    base = {k: v for k, v in os.environ.items()
            if k not in ("JAX_COMPILATION_CACHE_DIR", "SPHJAX_CACHE", "JAX_COMPILATION_CACHE_MAX_SIZE",
                         "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")}
    res = subprocess.run([sys.executable, "-c", RUN, str(out)], env=dict(base, **env),
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["rc"] == 0, res.stderr[-2000:]
    return dict(out, stderr=res.stderr)


def frames(out):
    with h5py.File(out / "run.h5") as f:
        return {k: f[k][()] for k in ("time", "position", "velocity", "density")}


def test_a_second_run_reads_every_program_back_and_gives_the_same_numbers(tmp_path):
    xdg = tmp_path / "xdg"
    cold = run(tmp_path / "cold", XDG_CACHE_HOME=str(xdg))
    warm = run(tmp_path / "warm", XDG_CACHE_HOME=str(xdg))
    where = xdg / "sphjax" / "xla" / machine_key()     # a folder per CPU
    assert cold["dir"] == warm["dir"] == str(where)
    assert cold["misses"] > 0 and cold["hits"] == 0
    assert len(list(where.glob("*-cache"))) >= cold["misses"]
    assert warm["misses"] == 0 and warm["hits"] == cold["misses"]
    # reading programs back logs nothing (XLA's loader would: two lines per program, jax#38445)
    assert "cpu_aot_loader" not in warm["stderr"] and len(warm["stderr"].splitlines()) <= 2
    cold_frames, warm_frames = frames(tmp_path / "cold"), frames(tmp_path / "warm")
    assert len(cold_frames["time"]) >= 2
    for k, v in cold_frames.items():
        np.testing.assert_array_equal(warm_frames[k], v, err_msg=k)


def test_off_and_a_users_own_jax_cache_are_respected(tmp_path):
    xdg = tmp_path / "xdg"
    off = run(tmp_path / "off", XDG_CACHE_HOME=str(xdg), SPHJAX_CACHE="off")
    assert off["dir"] is None and off["hits"] == off["misses"] == 0 and not (xdg / "sphjax").exists()
    own = tmp_path / "own"
    mine = run(tmp_path / "mine", XDG_CACHE_HOME=str(xdg), JAX_COMPILATION_CACHE_DIR=str(own))
    assert mine["dir"] == str(own) and mine["misses"] > 0 and not (xdg / "sphjax").exists()


def test_an_outgrown_cache_loses_the_programs_written_longest_ago(tmp_path):
    for i in range(10):  # 10 programs of 100 bytes, written at t = 0, 10, ..., 90 s
        p = tmp_path / f"program{i}-cache"
        p.write_bytes(b"x" * 100)
        os.utime(p, (1000 + 10 * i, 1000 + 10 * i))
    assert prune(tmp_path, 1000) == 0 and len(list(tmp_path.iterdir())) == 10  # at the cap
    assert prune(tmp_path, 800) == 4    # over it: down to 3/4 of it (600), the oldest first
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"program{i}-cache" for i in range(4, 10)]


def test_the_cache_turns_on_with_a_jax_that_lacks_the_private_log_switch(tmp_path):
    """enable() hushes XLA's C++ log through a private module of JAX's; a JAX without it (the
    GPU machine's own may be another version) still gets the cache, and nothing is raised."""
    code = textwrap.dedent("""
        import sys
        import jax._src.lib as lib
        if hasattr(lib, "utils"):
            delattr(lib, "utils")
        sys.modules["jax._src.lib.utils"] = None     # its import now raises ImportError
        import jax
        from sphjax import compile_cache
        print(compile_cache.enable(sys.argv[1]), jax.config.jax_compilation_cache_dir)
    """)
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "SPHJAX_CACHE", "TF_CPP_MIN_LOG_LEVEL")}
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    where, configured = res.stdout.split()
    assert where == configured == str(tmp_path / machine_key())
