"""calibrate/plots.py's fit_vs_observed.png: each panel's axis in its quantity's unit (a probe's
own), the title naming the loss that was fitted. A tiny fake fit result; no simulation."""
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

from calibrate import observations, plots
from calibrate.observations import Observations
from sphjax import case, probes

ROWS = [("sediment_height", 0.1, 0.05), ("sediment_height", 0.2, 0.05),
        ("probe:H1", 0.1, np.nan), ("probe:H1", 0.2, np.nan),
        ("probe:P2", 0.1, np.nan), ("probe:P2", 0.2, np.nan),
        ("probe:v_u", 0.1, np.nan), ("probe:v_u", 0.2, np.nan)]


def fake_fit(loss):
    q, t, x = zip(*ROWS)
    value = np.linspace(1.0, 2.0, len(ROWS))
    obs = Observations(q, np.array(t), np.array(x), value, np.ones(len(ROWS)))
    res = dict(predictions=(value * 1.01).tolist(), error=0.0123, loss=loss)
    return res, obs


def lobovsky_units():
    """The Lobovsky case's gauges (H1, m) and pressure sensors (P2, Pa), and a velocity probe."""
    specs = case.load("dam_break_lobovsky")["probes"] + [dict(name="v", kind="velocity")]
    return observations.units(probes.column_units(specs))


def drawn(fig):
    """Each panel's y label (in order), and the figure's title."""
    return [ax.get_ylabel() for ax in fig.axes], fig.get_suptitle()


@pytest.mark.parametrize("loss, what", [("eq26", "eq. 26 error"), ("lsq", "RMS residual")])
def test_fit_vs_observed_png_title_names_the_loss(loss, what, tmp_path, monkeypatch):
    """plots.all as the notebook calls it (no units): the saved figure's title names the loss,
    and a probe's axis claims no unit it was not given (it said m, also for a pressure)."""
    saved, savefig = {}, Figure.savefig

    def spy(fig, path, **kwargs):
        saved[Path(path).name] = drawn(fig)
        savefig(fig, path, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    res, obs = fake_fit(loss)
    plots.all(dict(res, method="lm", names=["sediment.mu_B"],
                   history=[dict(iter=0, error=0.0123, grad_norm=0.1)]), obs, tmp_path)
    assert saved["fit_vs_observed.png"] == (
        ["probe:H1", "probe:P2", "probe:v_u", "sediment_height (m)"],
        f"fitted vs observed: {what} 0.0123")


def test_fit_vs_observed_axes_in_each_quantitys_unit():
    """m for heights and gauges, the probe's own unit for a pressure sensor and a velocity."""
    res, obs = fake_fit("lsq")
    fig = plots.fit_vs_observed(res, obs, lobovsky_units())
    try:
        assert drawn(fig) == (["probe:H1 (m)", "probe:P2 (Pa)", "probe:v_u (m/s)",
                               "sediment_height (m)"], "fitted vs observed: RMS residual 0.0123")
    finally:
        plt.close(fig)
