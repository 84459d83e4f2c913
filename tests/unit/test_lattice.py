"""Every particle of a case sits on the tank's dp lattice (centres (i + 1/2) dp), a block, the
gate and the walls each taking the cells whose centres lie in them (`checks.lattice`): wherever
two of them meet, neighbours are dp apart, whatever dp. The old fill (each block from its own
corner, round(side / dp) rows; the gate at gate.x + dp/2) left the lab case's water 0.71 dp from
the gate at the paper's dp 0.007 and 1.29 dp above the bed, 0.67 dp above it at dp 0.006, the
gate 1.5 dp from the water at dp 0.02, and the two-phase still tank at dp 0.02 without the
inner column of its right wall."""
import numpy as np
import pytest

from sphjax import Phase, case, checks


def built(name, dp):
    cfg = case.load(name, [f"dp={dp}"])
    _, p, _ = case.build(cfg)
    return cfg, np.asarray(p.position, float), np.asarray(p.phase)


@pytest.mark.parametrize("name, dp", [("lab_gate", 0.007), ("lab_gate", 0.006),
                                      ("lab_gate", 0.02), ("lab_gate", 0.014),
                                      ("still_tank_two_phase", 0.02), ("rondon_loose", 0.01)])
def test_every_particle_sits_on_the_lattice_in_a_cell_of_its_own(name, dp):
    cfg, pos, _ = built(name, dp)
    cell = pos / dp - 0.5
    np.testing.assert_allclose(cell, np.round(cell), atol=1e-6)
    cells = {tuple(c) for c in np.round(cell).astype(int)}
    assert len(cells) == len(pos)  # no two particles on one cell
    assert checks.particle_count(cfg) == len(pos)


@pytest.mark.parametrize("dp", [0.007, 0.006, 0.02, 0.014, 0.01])
def test_the_lab_case_water_meets_the_bed_and_the_gate_one_dp_apart(dp):
    _, pos, phase = built("lab_gate", dp)
    water, bed, gate = (pos[phase == k] for k in (Phase.WATER, Phase.SEDIMENT, Phase.GATE))
    under_water = bed[bed[:, 0] < water[:, 0].max() + 1e-9]
    assert water[:, 1].min() - under_water[:, 1].max() == pytest.approx(dp)
    assert gate[:, 0].min() - water[:, 0].max() == pytest.approx(dp)
    assert gate[:, 1].min() - bed[:, 1].max() == pytest.approx(dp)   # the gate stands on the bed
    walls = pos[phase == Phase.WALL]
    right = walls[walls[:, 0] > bed[:, 0].max()]
    assert right[:, 0].min() - bed[:, 0].max() == pytest.approx(dp)


def test_the_lattice_takes_the_cells_whose_centres_lie_in_a_side():
    assert checks.lattice(0.0, 0.25, 0.02) == (0, 12)      # 12.5 dp: the centre on 0.25 is out
    assert checks.lattice(0.25, 0.5, 0.02) == (12, 13)     # ... and the next block's first
    assert checks.lattice(0.1, 0.6, 0.007) == (14, 72)
    assert checks.lattice(0.0, 0.1, 0.007) == (0, 14)      # the bed below it: no cell shared
    for dp in (0.007, 0.006, 0.02, 0.0084, 0.013):          # touching sides share no cell, and
        (a0, na), (b0, _) = checks.lattice(0.0, 0.23, dp), checks.lattice(0.23, 0.61, dp)
        assert a0 + na == b0                               # leave none between them


@pytest.mark.parametrize("name, dp", [("rondon_loose", 0.0048), ("lab_gate", 0.007),
                                      ("lab_gate", 0.01)])
def test_the_initial_pressure_is_the_weight_of_the_particles_above(name, dp):
    """The hydrostatic start counted a column on two blocks' shared edge in both (rondon_loose
    at dp 0.0048: 2,301 Pa at x = 0.06 against 967 Pa beside it), and took each block's stated
    top, not its built one: each particle's pressure is the weight of its column above it."""
    cfg = case.load(name, [f"dp={dp}"])
    _, p, _ = case.build(cfg)
    nf = int(np.sum(np.asarray(p.phase) <= Phase.SEDIMENT))
    pos, rho, rho0 = (np.asarray(a, float)[:nf] for a in (p.position, p.density, p.rho0))
    pressure = cfg["c0"] ** 2 * rho0 / 7.0 * ((rho / rho0) ** 7 - 1.0)  # eq. 14, inverted
    column = np.round(pos[:, 0] / dp - 0.5)
    for i in range(0, nf, max(1, nf // 300)):
        above = (column == column[i]) & (pos[:, 1] > pos[i, 1] + 1e-9)
        weight = cfg["gravity"] * dp * (np.sum(rho0[above]) + 0.5 * rho0[i])
        assert pressure[i] == pytest.approx(weight, rel=1e-4, abs=1e-3), (i, pos[i])
