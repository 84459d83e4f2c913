"""sphjax: differentiable 2D weakly-compressible SPH for dam breaks over sediment (JAX)."""
__version__ = "0.1.0"

from .case import CaseError, build, load  # noqa: E402
from .rollout import Unstable, scan_steps, simulate  # noqa: E402
from .scene import Particles, Scene  # noqa: E402
from .state import Params, Phase, State  # noqa: E402
from .step import make_step  # noqa: E402

__all__ = ["CaseError", "Params", "Particles", "Phase", "Scene", "State", "Unstable", "build",
           "load", "make_step", "scan_steps", "simulate"]
