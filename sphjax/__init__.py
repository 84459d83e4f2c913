"""sphjax: differentiable 2D weakly-compressible SPH for dam breaks over sediment (JAX).

The names below are imported on first use (PEP 562), so `import sphjax` is quick and starts no
XLA backend: a multi-process run must call `jax.distributed.initialize` before anything computes
(`sphjax ensemble --coordinator ...`, sphjax/distributed.py)."""
import importlib

__version__ = "0.1.0"

_EXPORTS = {"CaseError": "case", "build": "case", "load": "case", "Unstable": "rollout",
            "scan_steps": "rollout", "simulate": "rollout", "Particles": "scene",
            "Scene": "scene", "Params": "state", "Phase": "state", "State": "state",
            "make_step": "step"}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
