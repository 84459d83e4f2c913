"""Every shipped case file validates, builds and runs two frames at a coarse spacing."""
from pathlib import Path

import numpy as np
import pytest

from sphjax import case, rollout

CASES = sorted((Path(__file__).parents[2] / "cases").glob("*.toml"))


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_case_runs_two_frames(path):
    cfg = case.load(path)
    coarse = min(min(b["width"], b["height"]) for b in cfg["blocks"]) / 4
    cfg = case.load(path, [f"dp={max(cfg['dp'], coarse)}", f"t_end={2 * cfg['output_interval']}"])
    scene, particles, params = case.build(cfg)
    out = rollout.simulate(scene, particles, params, progress=False)
    assert out["steps"] == 2 * scene.steps_per_frame
    assert np.all(np.isfinite(np.asarray(out["final_state"].position)))
