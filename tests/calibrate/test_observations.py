import numpy as np
import pytest

from calibrate import observations
from sphjax.case import CaseError

GOOD = """# my lab curves
quantity,t,x,value,weight
sediment_height,0.10,0.05,0.082,1
free_surface,0.32,0.10,0.214,
water_front,0.40,,0.62,2
"""


def test_good_file_round_trip(tmp_path):
    p = tmp_path / "obs.csv"
    p.write_text(GOOD)
    obs = observations.load(p, t_end=1.0)
    assert obs.quantity == ("sediment_height", "free_surface", "water_front")
    assert np.isnan(obs.x[2]) and list(obs.weight) == [1.0, 1.0, 2.0]
    observations.save(obs, tmp_path / "again.csv")
    again = observations.load(tmp_path / "again.csv")
    np.testing.assert_array_equal(again.value, obs.value)


@pytest.mark.parametrize("row, message", [
    ("depth,0.1,0.05,0.08", "line 4, quantity = 'depth': expected one of sediment_height"),
    ("sediment_height,abc,0.05,0.08", "line 4, t = 'abc': expected a number"),
    ("sediment_height,5.0,0.05,0.08", "line 4, t = 5.0: outside the simulated 0..1 s"),
    ("sediment_height,0.1,,0.08", "line 4, x = '': expected a number"),
    ("water_front,0.1,0.3,0.08", "line 4, x = '0.3': must be empty for water_front"),
    ("sediment_height,0.1,0.05,0.08,-1", "line 4, weight = -1.0: expected a positive number"),
])
def test_bad_rows_give_one_line_errors(tmp_path, row, message):
    """The message names the file's own line (the comment line counts)."""
    p = tmp_path / "bad.csv"
    p.write_text("# my lab, run 3\nquantity,t,x,value,weight\nsediment_height,0.1,0.05,0.08\n"
                 + row + "\n")
    with pytest.raises(CaseError) as e:
        observations.load(p, t_end=1.0)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_a_fifth_column_other_than_weight_is_refused(tmp_path):
    p = tmp_path / "sigma.csv"
    p.write_text("quantity,t,x,value,sigma\nsediment_height,0.1,0.05,0.08,0.01\n")
    with pytest.raises(CaseError, match=r"header = 'quantity,t,x,value,sigma': expected "
                                        r"'quantity,t,x,value\[,weight\]'"):
        observations.load(p)


def test_shipped_datasets_convert():
    r = observations.from_dataset("rondon_loose", t_end=2.0)
    assert "sediment_front" in r.quantity and "sediment_height" in r.quantity
    assert r.t.max() <= 2.0 and np.all(r.value[np.array(r.quantity) == "sediment_height"] > 0)
    b = observations.from_dataset("birnbaum", t_end=5.0)
    assert set(b.quantity) == {"sediment_front"} and abs(b.value[0] - 0.2) < 0.03
