"""`Scene`: the static, hashable description that decides what `make_step` traces, and
`Particles`: the initial particle arrays of a case (numpy, host side).

A scene's Python flags select physics terms when the step is built; a term that is off is never
traced (no multiply-by-zero, no `where`)."""
from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Scene:
    n_fluid: int                 # fluid particles come first in every array
    n_total: int                 # fluid + boundary particles
    dp: float                    # initial particle spacing, m
    h: float                     # smoothing length, m
    dt: float                    # fixed time step, s (from the bounds at start, see case.py)
    steps_per_frame: int         # steps between two output frames (one scanned chunk)
    n_frames: int                # frames after the initial one
    continuity: str = "eq12"     # "eq12" single phase | "eq13" two phase
    pressure: str = "eq6"        # "eq6" single phase | "eq7" two phase
    artificial_viscosity: bool = True
    laminar_viscosity: bool = True
    xsph: bool = True
    wall_pressure: bool = True   # boundary rows support the pressure gradient (boundaries.py)
    sediment_law: str | None = None  # rheology of the sediment phase; None: no sediment traced
    gate: bool = False           # a gate of boundary particles lifted at params.gate_speed
    skin: float = 0.0            # Verlet skin, m
    capacity_multiplier: float = 1.25
    origin: tuple = (0.0, 0.0)   # lower-left corner of the neighbour-search box, m
    box: tuple = (1.0, 1.0)      # size of the neighbour-search box, m
    cfl: float = 0.25            # safety factor of eq. 19-21
    density_diffusion: str = "none"  # "none" | "molteni" | "fourtakas" (physics/density_diffusion.py)
    integrator: str = "predictor_corrector"  # or "verlet", one evaluation per step (integrate.py)
    tank: tuple | None = None    # (length, height) m: the walls' inside, for the exclusion test
    stop_after_excluded: float = 0.0  # > 0: exclude bad particles, stop past this fraction of the fluid
    precision: str = "float32"

    @property
    def cutoff(self) -> float:
        return 2.0 * self.h


@dataclasses.dataclass(frozen=True, eq=False)
class Particles:
    """Initial particle arrays (numpy), N = n_fluid + n_boundary, fluid first.

    position (N, 2) m, velocity (N, 2) m/s, density (N,) kg/m^3 (hydrostatic at t = 0),
    mass (N,) kg/m, rho0 (N,) kg/m^3, phase (N,) int8 (state.Phase), normal (N, 2) wall normal
    pointing into the fluid (zero for fluid rows).
    """

    position: np.ndarray
    velocity: np.ndarray
    density: np.ndarray
    mass: np.ndarray
    rho0: np.ndarray
    phase: np.ndarray
    normal: np.ndarray
