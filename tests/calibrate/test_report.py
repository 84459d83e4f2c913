"""The fit's closing words: a parameter that ends on its bound is said to be there, not
reported as determined by the data (a Gauss-Newton standard error knows no box)."""
from calibrate import report

NAMES = ["sediment.K", "sediment.n", "sediment.tau_B"]
BOUNDS = [[1.0, 50.0], [0.5, 1.5], [0.0005, 5.0]]


def test_a_value_on_its_bound_is_reported_there_with_the_flag_that_widens_it():
    # the plain Birnbaum fit of 2026-12-21 ended so: tau_y on its default upper bound, its
    # standard error 3 % ("well determined" before)
    lines = report.identifiability(NAMES, [15.65, 1.164, 4.99999], [0.4, 0.018, 0.17],
                                   [[1, 0, -0.71], [0, 1, 0], [-0.71, 0, 1]], bounds=BOUNDS)
    assert lines[0].endswith("well determined by the data")
    assert "at its upper bound" in lines[2] and "--bounds sediment.tau_B=LO:HI" in lines[2]
    assert "well determined" not in lines[2]
    low = report.identifiability(NAMES[:1], [1.0], [0.01], [[1.0]], bounds=BOUNDS[:1])
    assert "at its lower bound" in low[0]


def test_inside_the_box_the_words_follow_the_standard_error():
    lines = report.identifiability(NAMES[:2], [10.0, 1.0], [3.0, 0.9], [[1, 0.95], [0.95, 1]],
                                   bounds=BOUNDS[:2])
    assert "loosely determined" in lines[0] and "NOT determined" in lines[1]
    assert "correlated (r = +0.95)" in lines[2] and "a combination of them" in lines[2]
    assert "raising or lowering both together fits almost as well" in lines[2], lines[2]
    anti = report.identifiability(NAMES[:2], [10.0, 1.0], [3.0, 0.9], [[1, -0.8], [-0.8, 1]])
    assert "raising one and lowering the other fits almost as well" in anti[2], anti[2]
    assert "a combination of them" not in anti[2]


def test_a_value_within_a_standard_error_of_its_bound_is_said_to_be_near_it():
    # a first Birnbaum run of 2026-12-21 ended so (tau_y 4.87 +- 0.16 with the bound at 5):
    # inside the box, but the box may be holding it
    lines = report.identifiability(NAMES, [16.61, 1.111, 4.87], [0.16, 0.0083, 0.16],
                                   [[1, -0.76, 0], [-0.76, 1, 0], [0, 0, 1]], bounds=BOUNDS)
    assert "near" not in lines[0] and "bound" not in lines[1]
    assert lines[2].startswith("sediment.tau_B = 4.87 +- 0.16 (3 %): well determined by the data; "
                               "but within one standard error of its upper bound 5: the box may "
                               "be holding it"), lines[2]
    assert "--bounds sediment.tau_B=LO:HI" in lines[2] and "--start global" in lines[2]
    far = report.identifiability(NAMES[2:], [4.0], [0.16], [[1.0]], bounds=BOUNDS[2:])
    assert "bound" not in far[0]


def test_a_fit_that_started_from_the_grid_is_not_sent_to_the_grid_again():
    # the Birnbaum fit with --start global of 2026-12-24 ended near tau_y's lower bound; its
    # advice named the --start global it had run
    args = (NAMES, [25.35, 0.8935, 0.0005833], [0.15, 0.014, 0.01],
            [[1, -0.81, 0], [-0.81, 1, 0.76], [0, 0.76, 1]])
    plain = report.identifiability(*args, bounds=BOUNDS)
    grid = report.identifiability(*args, bounds=BOUNDS, started_global=True)
    assert "--start global" in plain[2] and "--start global" not in grid[2], grid[2]
    assert "--bounds sediment.tau_B=LO:HI to see)" in grid[2], grid[2]
    on = report.identifiability(NAMES[:1], [1.0], [0.01], [[1.0]], bounds=BOUNDS[:1],
                                started_global=True)
    assert on[0].endswith("widen it with --bounds sediment.K=LO:HI"), on[0]
