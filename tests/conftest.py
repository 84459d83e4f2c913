import atexit
import os
import shutil
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
# JAX's persistent compilation cache in a directory of this session's own (removed at exit):
# the suite's xdist workers (`pytest -n 2`), subprocesses and notebook kernels inherit it, so a
# program that a test, a CLI run and a notebook all compile (the same case at the same settings
# and XLA flags) is compiled once.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache = tempfile.mkdtemp(prefix="sphjax-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")

from sphjax import case, rollout  # noqa: E402


@pytest.fixture
def run_case():
    """Run a packaged case with overrides; returns (scene, particles, frames, summary)."""

    def _run(name, *overrides, **kw):
        cfg = case.load(f"{os.path.dirname(__file__)}/../cases/{name}.toml", list(overrides))
        scene, particles, params = case.build(cfg)
        frames = []
        summary = rollout.simulate(scene, particles, params, progress=False,
                                   on_frame=lambda k, s: frames.append(jax.device_get(s)), **kw)
        return scene, particles, frames, summary

    return _run


@pytest.fixture
def x64():
    """float64 for the duration of one test."""
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)
