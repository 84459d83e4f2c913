"""Bad case input (case files, --set) is refused by `case.load`, before any array is built, with
one line naming the keys and values; `sphjax run` then exits 2 and makes no output folder. Every
shipped case is still accepted."""
from pathlib import Path

import pytest

from sphjax import case, checks
from sphjax_cli import main

CASES = sorted((Path(__file__).parents[2] / "cases").glob("*.toml"))
STILL = Path(__file__).parents[2] / "cases" / "still_tank.toml"
GATE = ["dp=0.05", "t_end=0.02"]  # lab_gate, coarse and short


def refused(name, overrides):
    """The one-line message of the CaseError that loading `name` with `overrides` raises."""
    with pytest.raises(case.CaseError) as e:
        case.load(name, overrides)
    assert "\n" not in str(e.value)
    return str(e.value)


def test_a_dp_too_fine_for_memory_is_refused_naming_dp_and_the_count():
    message = refused("still_tank", ["dp=1e-5"])
    assert message.startswith("dp = 1e-05: the case would have 2.5e+09 particles, over the "
                              "5e+07 that memory can hold in float32"), message
    assert "use dp >= 7.4e-05" in message
    # float64 takes twice the bytes per particle: half the count
    assert "over the 2e+07" in refused("still_tank", ["dp=1e-4", "precision='float64'"])


@pytest.mark.parametrize("overrides", [[], ["dp=0.01"]])
def test_the_particle_count_is_what_build_makes(overrides):
    cfg = case.load("lab_gate", overrides)
    assert checks.particle_count(cfg) == case.build(cfg)[0].n_total


def test_a_case_file_that_is_not_utf8_is_refused(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(STILL.read_bytes().replace(b"# A tank", b"# A tank \xe9"))
    message = refused(str(bad), [])
    assert message == f"{bad}: byte 0xe9 at offset 9 is not UTF-8: a case file must be UTF-8 text"


def test_overlapping_fluid_blocks_are_refused(tmp_path):
    second = '\n[[blocks]]\nphase = "water"\nx = 0.1\ny = 0.1\nwidth = 0.2\nheight = 0.2\n'
    path = tmp_path / "overlap.toml"
    path.write_text(STILL.read_text() + second)
    assert refused(str(path), ["dp=0.05"]) == (
        "blocks.1 = x 0.1..0.3 m, y 0.1..0.3 m: overlaps blocks.0 = x 0..0.5 m, y 0..0.5 m; "
        "fluid blocks may touch, not overlap")


@pytest.mark.parametrize("overrides, start", [
    (["gate.x=0.1"], "gate.x = 0.1: the gate (x 0.1..0.2 m, y 0.1..0.75 m) cuts through "
                     "blocks.1 (x 0..0.25 m, y 0.1..0.6 m)"),
    (["gate.bottom=0.9"], "gate.bottom = 0.9: must be below gate.height = 0.75"),
    (["gate.x=0.99"], "gate.x = 0.99, gate.height = 0.75: the gate must stand inside the tank: "
                      "0 < gate.x <= 0.9 m"),
    (["gate.bottom=0.0"], "gate.x = 0.25: the gate (x 0.25..0.35 m, y 0..0.75 m) cuts through "
                          "blocks.0"),   # down through the sediment bed
])
def test_a_gate_through_a_block_upside_down_or_outside_the_tank_is_refused(overrides, start):
    message = refused("lab_gate", GATE + overrides)
    assert message.startswith(start), message


@pytest.mark.parametrize("path", CASES, ids=lambda p: p.stem)
@pytest.mark.parametrize("overrides", [[], ["dp=0.02"]], ids=["own dp", "dp 0.02"])
def test_every_shipped_case_is_accepted(path, overrides):
    case.load(path, overrides)


@pytest.mark.parametrize("override, start", [
    ("observe.stations=[7.0]", "observe.stations = [7.0]: station x = 7.0 is outside the tank "
                               "(0..1.0 m)"),
    ("observe.profile_times=[9.0]", "observe.profile_times = [9.0]: t = 9.0 s is after the "
                                    "run's end (t_end = 0.02 s)"),
    ("plot.times=[0.0, 5.0]", "plot.times = [0.0, 5.0]: t = 5.0 s is after the run's end"),
])
def test_stations_outside_the_tank_and_times_after_the_run_are_refused(override, start):
    message = refused("lab_gate", GATE + [override])
    assert message.startswith(start), message


def test_a_case_files_own_times_past_its_own_end_are_refused(tmp_path):
    path = tmp_path / "late.toml"
    path.write_text(STILL.read_text().replace("times = [0.0, 1.0, 2.0]", "times = [0.0, 3.0]"))
    assert refused(str(path), []).startswith("plot.times = [0.0, 3.0]: t = 3.0 s is after")


def test_a_shipped_case_shortened_by_t_end_keeps_its_own_times():
    cfg = case.load("lab_gate", GATE)   # its plot and profile times lie past 0.02 s
    assert cfg["plot.times"][-1] > cfg["t_end"]


def test_probes_whose_csv_columns_clash_are_refused(tmp_path):
    probes = ('\n[[probes]]\nname = "v"\nkind = "velocity"\nx = 0.25\ny = 0.2\n'
              '\n[[probes]]\nname = "v_u"\nkind = "pressure"\nx = 0.25\ny = 0.1\n')
    path = tmp_path / "clash.toml"
    path.write_text(STILL.read_text() + probes)
    assert refused(str(path), ["dp=0.05"]).startswith(
        "probes.1.name = 'v_u': its column 'v_u' is also a column of probes.0")


def test_a_viscosity_cap_too_high_for_explicit_steps_is_refused_on_load():
    message = refused("lab_gate", GATE + ["sediment.mu_max=1e6"])
    assert message.startswith("sediment.mu_max = 1e+06: the viscous limit"), message


@pytest.mark.parametrize("override, message", [
    ("physics.density_diffusion=1",
     "physics.density_diffusion = 1: expected one of 'none', 'molteni', 'fourtakas'"),
    ("precision=32", "precision = 32: expected one of 'float32', 'float64'"),
    ("h_over_dp='a'", "h_over_dp = 'a': expected a number in [1.0, 3.0]"),
])
def test_a_value_of_the_wrong_type_names_what_is_allowed(override, message):
    assert refused("still_tank", [override]) == message


@pytest.mark.parametrize("override, message", [
    ("name=''", "name = '': expected letters, digits, '_', '-' or '.' (it names the output "
                "folder, runs/<name>)"),
    ("name='../x'", "name = '../x': expected letters, digits"),
    ("probe_interval=10", "probe_interval = 10.0: must not exceed t_end = 0.3"),
])
def test_a_name_that_cannot_name_a_folder_and_a_probe_interval_past_the_end_are_refused(
        override, message):
    """The old code ran `--set name=` into runs/ itself, and a probe interval longer than the
    run into a probes.csv of its t = 0 row alone (no probes.png)."""
    assert refused("dam_break_lobovsky", ["dp=0.03", "t_end=0.3", override]).startswith(message)


def test_a_t_end_between_two_frames_is_warned_about():
    assert checks.warnings(case.load("still_tank", ["dp=0.05", "t_end=0.12"])) == [
        "warning: t_end = 0.12 s is not a whole number of output_interval = 0.05 s: the run "
        "ends at its frame 3, t = 0.15 s"]
    assert checks.warnings(case.load("still_tank", ["dp=0.05", "t_end=0.15"])) == []


def test_a_case_file_with_a_byte_order_mark_is_read(tmp_path):
    """Excel's "CSV UTF-8" and some editors write one; the old code refused the file with a
    header that printed the same as the expected one."""
    from calibrate import observations

    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + STILL.read_bytes())
    assert case.load(str(bom), [])["name"] == "still_tank"
    csv = tmp_path / "obs.csv"
    csv.write_bytes(b"\xef\xbb\xbfquantity,t,x,value\nwater_front,0.1,,0.5\n")
    assert observations.load(csv).quantity == ("water_front",)


def test_sphjax_run_refuses_a_gate_through_the_water_without_a_folder(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["run", "lab_gate", "--quiet", "--out", str(out)]
    for o in GATE + ["gate.x=0.1"]:
        argv += ["--set", o]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: gate.x = 0.1: the gate"), err
    assert not out.exists()


def test_a_shortened_run_read_back_from_its_attributes_still_validates():
    """`sphjax plot` re-validates a run's config from run.h5 (case.of_run)."""
    text = (Path(__file__).parents[2] / "cases" / "lab_gate.toml").read_text()
    cfg = case.of_run(dict(case=text, overrides=" ".join(GATE)))
    assert cfg["t_end"] == 0.02


def test_an_inline_table_set_merges_into_the_cases_table():
    """`--set 'sediment={K=20.0}'` used to replace the whole table: the Birnbaum case then ran
    Bingham-Cross at rho0 1650 (the defaults) instead of its own HBP at 1391, without a word."""
    cfg = case.load("birnbaum", ["sediment={K=20.0}"])
    own = case.load("birnbaum", [])
    assert cfg["sediment.K"] == 20.0 != own["sediment.K"]
    for key in ("sediment.law", "sediment.rho0", "sediment.tau_B", "sediment.n"):
        assert cfg[key] == own[key], key


@pytest.mark.parametrize("override, start", [
    ("c0=1e6", "cfl = 0.25, c0 = 1e+06, alpha = 0.02: the step of eq. 19-21 is dt = "),
    ("cfl=1e-12", "cfl = 1e-12, c0 = "),
    ("gravity=1e12", "cfl = 0.25, gravity = 1e+12: the step of eq. 19-21 is dt = "),
])
def test_a_step_too_small_names_the_keys_that_set_it(override, start):
    """The old message blamed water.mu, whose suggested cap did not help."""
    message = refused("still_tank", [override])
    assert message.startswith(start) and "below the 1e-07 s floor" in message, message
    assert "water.mu" not in message


def test_more_frames_than_a_run_file_should_hold_are_refused():
    """The old code started 20,000,000 frames (run.h5 growing without bound)."""
    assert refused("still_tank", ["output_interval=1e-7"]) == (
        "output_interval = 1e-07: 2e+07 frames to t_end = 2 s, over 1e+05; use output_interval "
        ">= 2e-05 s")


def test_a_time_given_in_an_inline_table_is_held_to_the_run():
    """set_keys saw `plot`, not plot.times, so a late time given this way passed as the case's
    own once t_end was shortened."""
    assert {"plot", "plot.times"} <= case.set_keys(["plot={times=[0.5]}"])
    assert refused("still_tank", ["t_end=0.1", "plot={times=[0.5]}"]).startswith(
        "plot.times = [0.5]: t = 0.5 s is after the run's end")
