"""Every shipped case file validates and builds with no warning at its own dp, and runs two frames
at a coarse spacing that keeps its blocks on the dp lattice, printing no warning and keeping dt
under the run's own stability bound (worst_dt_ratio <= 1)."""
import warnings
from pathlib import Path

import numpy as np
import pytest

from sphjax import case, checks, rollout

CASES = sorted((Path(__file__).parents[2] / "cases").glob("*.toml"))


def coarse_dp(path) -> float:
    """The coarsest dp >= the case's own with every block side on its lattice and >= 4 rows:
    the smallest block side divided by 4, 5, 6, ... until no lattice warning is left."""
    cfg = case.load(path)
    side = min(min(b["width"], b["height"]) for b in cfg["blocks"])
    for rows in range(4, 200):
        dp = side / rows
        if dp <= cfg["dp"] or not checks.lattice_warnings(case.load(path, [f"dp={dp!r}"])):
            return max(dp, cfg["dp"])
    return cfg["dp"]


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_shipped_dp_builds_without_warning(path, capsys):
    cfg = case.load(path)
    assert checks.warnings(cfg) == []
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
def test_case_runs_two_frames_without_warning(path, capsys):
    t_end = 2 * case.load(path)["output_interval"]
    cfg = case.load(path, [f"dp={coarse_dp(path)!r}", f"t_end={t_end}"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert checks.warnings(cfg) == []       # what `sphjax run` prints before the run
        scene, particles, params = case.build(cfg)
        out = rollout.simulate(scene, particles, params, progress=False)
    assert out["steps"] == 2 * scene.steps_per_frame
    assert np.all(np.isfinite(np.asarray(out["final_state"].position)))
    assert out["worst_dt_ratio"] <= 1.0, out["worst_dt_ratio"]  # the CLI warns past 1.25
    assert "warning" not in capsys.readouterr().err.lower()
    assert [str(w.message) for w in caught] == []
