import os

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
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
