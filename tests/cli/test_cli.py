import h5py
import numpy as np
import pytest

from sphjax import Phase
from sphjax_cli import main

CASE = "cases/still_tank.toml"
COARSE = ["--set", "dp=0.05", "--set", "t_end=0.1"]


@pytest.mark.parametrize("overrides, message", [
    (["dpp=0.02"], "error: dpp = 0.02: unknown key (did you mean 'dp'?)"),
    (["dp=abc"], "error: dp = 'abc': expected a positive number"),
    (["t_end=-1"], "error: t_end = -1: expected a positive number"),
    (["physics.continuity=eq99"], "error: physics.continuity = 'eq99': expected one of 'eq12', 'eq13'"),
    (["blocks.0.width=0.8"], "error: blocks.0 = x 0.0..0.8 m, y 0.0..0.5 m: outside the tank (0..0.5 m, 0..0.7 m)"),
    (["dp=0.4"], "error: dp = 0.4: too coarse, blocks.0.width = 0.5 m holds 1 particle(s) across; need dp <= 0.25"),
    (["dp"], "error: --set 'dp': expected key=value, e.g. --set dp=0.02"),
    (["precision=float16"], "error: precision = 'float16': expected one of 'float32', 'float64'"),
    (["dt_margin=1.5"], "error: dt_margin = 1.5: expected a number in [0.01, 1.0]"),
])
def test_bad_input_one_line_error(overrides, message, capsys, tmp_path):
    argv = ["run", CASE, "--out", str(tmp_path / "o")]
    for o in overrides:
        argv += ["--set", o]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(message), err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_bad_case_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(CASE).read().replace("c0 = 32.0", "c0 = \"fast\""))
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == "error: c0 = 'fast': expected a positive number"
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_low_c0_is_warned_not_refused(tmp_path, capsys):
    assert main(["run", CASE, "--out", str(tmp_path), "--quiet", *COARSE, "--set", "c0=20"]) == 0
    assert "warning: c0 = 20.0 m/s is below 10 sqrt(2 g H)" in capsys.readouterr().err


def test_block_off_the_dp_lattice_is_warned_with_its_built_size():
    from sphjax import case, checks

    cfg = case.load(CASE, ["dp=0.03"])        # 0.5 m = 16.67 dp: built as 17 particles
    (warning,) = checks.lattice_warnings(cfg)
    assert warning.startswith("warning: blocks.0 = 0.5 x 0.5 m is 16.67 x 16.67 dp (dp = 0.03): "
                              "built as 17 x 17 particles = 0.51 x 0.51 m"), warning
    scene, particles, _ = case.build(cfg)
    assert scene.n_fluid == 17 * 17
    assert checks.lattice_warnings(case.load(CASE, ["dp=0.05"])) == []


def test_block_corner_off_the_dp_lattice_is_warned_with_where_it_is_built():
    from sphjax import case, checks

    # the right size (9 x 10 particles) but its corner 0.02 m = 0.4 dp off the x lattice lines
    cfg = case.load(CASE, ["dp=0.05", "blocks.0.x=0.02", "blocks.0.width=0.45"])
    (warning,) = checks.lattice_warnings(cfg)
    assert warning.startswith("warning: blocks.0's corner (x, y) = (0.02, 0.0) m is (0.40, 0.00) dp"), warning
    assert "built from (0, 0) m" in warning
    scene, particles, _ = case.build(cfg)
    assert scene.n_fluid == 9 * 10
    x = np.asarray(particles.position)[:scene.n_fluid, 0]
    assert np.isclose(x.min(), 0.025) and np.isclose(x.max(), 0.425)  # the lattice's, not 0.045
    assert checks.lattice_warnings(case.load(CASE, ["dp=0.05", "blocks.0.width=0.45"])) == []


def test_smoke_run_writes_documented_hdf5(tmp_path):
    assert main(["run", CASE, "--out", str(tmp_path), "--quiet", *COARSE]) == 0
    with h5py.File(tmp_path / "run.h5") as f:
        n_frames, n = f["position"].shape[:2]
        assert n_frames == 3 and f["time"].shape == (3,)
        assert f["velocity"].shape == (3, n, 2)
        assert f["density"].shape == f["pressure"].shape == (3, n)
        phase = f["phase"][()]
        nf = f.attrs["n_fluid"]
        assert set(phase[:nf]) == {Phase.WATER} and set(phase[nf:]) == {Phase.WALL}
        assert f.attrs["status"] == "complete" and f.attrs["dp"] == 0.05
        assert "still_tank" in f.attrs["case"] and f.attrs["version"]
        np.testing.assert_allclose(f["time"][()], [0.0, 0.05, 0.1], atol=1e-6)
    assert (tmp_path / "run.xdmf").read_text().count("<Grid Name=\"frame") == 3
    assert list(tmp_path.glob("snapshot_*.png")) and (tmp_path / "kinetic_energy.png").exists()
    assert main(["plot", str(tmp_path), "--times", "0.05"]) == 0
    assert (tmp_path / "snapshot_t0.050.png").exists()


def test_unstable_run_stops_with_message_and_keeps_frames(tmp_path, capsys):
    code = None
    try:
        code = main(["run", CASE, "--out", str(tmp_path), "--quiet", "--set", "dp=0.05",
                     "--set", "t_end=2", "--set", "cfl=6"])
    except SystemExit as e:
        code = e.code
    assert code == 3
    err = capsys.readouterr().err
    assert "error: unstable at step" in err and "particle" in err and "lower `cfl`" in err
    with h5py.File(tmp_path / "run.h5") as f:
        assert f["time"].shape[0] >= 1
        assert np.all(np.isfinite(f["position"][()]))  # no NaN frame written
        assert f.attrs["status"].startswith("unstable at step")


def test_progress_line_says_compiling_on_the_first_frame():
    import io
    import time
    from types import SimpleNamespace

    from sphjax import rollout

    scene, stream = SimpleNamespace(steps_per_frame=10, dt=1e-3, n_frames=5), io.StringIO()
    rate = rollout.Rate(scene)
    rate.add(1, 3.0)  # the first frame: compiling
    rollout.show_progress(scene, 1, rate, time.perf_counter(), stream)
    first = stream.getvalue()
    assert "compiling" in first and "nan" not in first.lower(), first
    rate.add(2, 0.5)
    rollout.show_progress(scene, 2, rate, time.perf_counter(), stream)
    assert "20 steps/s  ETA 2 s" in stream.getvalue()


def test_the_solver_package_never_imports_calibrate():
    """calibrate is built on sphjax; the `sphjax` command (sphjax_cli.py) sits above both."""
    import ast
    from pathlib import Path

    import sphjax

    for path in Path(sphjax.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            assert not any(n.split(".")[0] == "calibrate" for n in names), path


def test_dt_margin_is_the_fraction_of_the_starting_bound_that_dt_takes():
    from sphjax import case

    full, _, _ = case.build(case.load(CASE, ["dp=0.05", "dt_margin=1"]))
    half, _, _ = case.build(case.load(CASE, ["dp=0.05", "dt_margin=0.5"]))
    assert abs(half.dt / full.dt - 0.5) < 0.02 and half.cfl == full.cfl  # the bound is unchanged
