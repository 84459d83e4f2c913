"""The GPU table's script runs (issue 12, item 6): benchmarks/gpu_throughput.py's three kinds
of row (the forward dam-break chunk, value_and_grad, the lab-case ensemble) at a tiny size on
the CPU, as `benchmarks/gpu.sh` would on a GPU. A GPU run gets one try in a short lease, so a
change that breaks the script must fail here, not there."""
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "../../benchmarks"))
import gpu_throughput as gt  # noqa: E402


def test_forward_row_is_the_column_at_the_asked_size_without_overflow():
    row = gt.forward(1000, 4)
    # the 1 m x 2 m column at dp = sqrt(2 m^2 / N): N within a row or column of particles
    assert abs(row["n_fluid"] - 1000) < 2 * math.sqrt(1000)
    assert math.isclose(row["dp"], gt.dp_for(1000), rel_tol=1e-9)
    assert not row["overflow"] and not row["unstable"]
    assert row["particle_steps_per_s"] > 0 and row["steps"] == 4


def test_gradient_and_ensemble_rows_run():
    grad = gt.value_and_grad(1000, 3)
    assert grad["mode"] == "value_and_grad" and grad["particle_steps_per_s"] > 0
    ens = gt.lab_ensemble(2, 0.02, frames=2)
    assert ens["members"] == 2 and ens["steps"] > 0 and ens["particle_steps_per_s"] > 0


def test_a_failing_row_is_listed_and_the_next_still_runs():
    def out_of_memory():
        raise RuntimeError("RESOURCE_EXHAUSTED: out of memory\nsecond line")

    rows = gt.measure_rows([(dict(case="a", mode="forward", n=4e6), out_of_memory),
                            (dict(case="b", mode="forward", n=1e4), lambda: dict(case="b", x=1))])
    assert rows[0]["error"] == "RuntimeError: RESOURCE_EXHAUSTED: out of memory"
    assert "failed: RuntimeError" in gt._note(rows[0]) and gt._fmt(rows[0], "n_fluid", "{}") == "~4,000,000"
    assert rows[1]["x"] == 1 and "error" not in rows[1]
    # past the budget, the rows left are listed as skipped, not run
    ran = []
    rows = gt.measure_rows([(dict(case="c", mode="forward"), lambda: ran.append(1) or {})] * 2,
                           budget_s=-1.0)
    assert ran == [] and all("skipped" in r for r in rows)


def test_a_row_that_would_end_past_the_budget_is_skipped_and_each_row_is_reported():
    """A lease ends the command at its limit: a row whose expected time (the last forward row's,
    scaled by N) passes the budget is not started, nor any after it; on_row sees every row as it
    comes (gpu_throughput.py rewrites its table file there)."""
    import time
    seen = []

    def quick():
        time.sleep(0.05)
        return dict(case="d", mode="forward", x=1)

    todo = [(dict(case="d", mode="forward", n=1e4), quick),
            (dict(case="d", mode="ensemble", members=2), quick),
            (dict(case="d", mode="forward", n=1e6), quick),     # expected 100 x 0.05 s = 5 s
            (dict(case="d", mode="forward", n=1e4), quick)]
    rows = gt.measure_rows(todo, budget_s=2.0, on_row=lambda rows: seen.append(len(rows)),
                           started=time.time())
    assert [("skipped" in r) for r in rows] == [False, False, True, True]
    assert rows[0]["x"] == 1 and seen == [1, 2, 3, 4]
    # with room for it, the same row runs
    rows = gt.measure_rows(todo[:3], budget_s=60.0, started=time.time())
    assert all("skipped" not in r for r in rows)
