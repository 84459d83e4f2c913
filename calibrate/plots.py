"""Pictures of a fit: loss history, fitted vs observed, landscape."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import observations  # noqa: E402


def all(res, obs, out, units=None):
    """loss_history.png, fit_vs_observed.png (units: `fit_vs_observed`'s) and, with a
    landscape, landscape.png in `out`."""
    out = Path(out)
    h = res["history"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8), constrained_layout=True)
    ax.semilogy([r["iter"] for r in h], [r["error"] for r in h], "o-", label=loss_name(res))
    ax.semilogy([r["iter"] for r in h], [r["grad_norm"] for r in h], "s--", label="|grad|")
    ax.set(xlabel="iteration", title=f"{res['method']} fit of {', '.join(res['names'])}")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(out / "loss_history.png", dpi=120)
    plt.close(fig)

    fig = fit_vs_observed(res, obs, units)
    fig.savefig(out / "fit_vs_observed.png", dpi=120)
    plt.close(fig)

    if "landscape" in res:
        landscape(res, out / "landscape.png")


def loss_name(res) -> str:
    """What res["error"] is: eq. 26's error, or the RMS residual of --loss lsq."""
    return "RMS residual" if res.get("loss") == "lsq" else "eq. 26 error"


def landscape(res, path):
    """log10 error over the grid (blank where a rollout failed), the start, the fit and the
    grid's best point."""
    L = res["landscape"]
    g0, g1 = np.asarray(L["values_0"]), np.asarray(L["values_1"])
    err = np.array(L["error"], float)   # NaN (or null, read back from JSON): a failed member
    what = loss_name(res)
    fig, ax = plt.subplots(figsize=(5.5, 4.5), constrained_layout=True)
    if np.any(np.isfinite(err)):
        cs = ax.contourf(g0, g1, np.log10(np.maximum(err, 1e-300)).T, 20)
        fig.colorbar(cs, ax=ax, label=f"log10 {what}")
        i, j = np.unravel_index(np.nanargmin(err), err.shape)
        ax.plot(g0[i], g1[j], "wx", ms=9, label=f"best on the grid ({err[i, j]:.3g})")
    P0, P1 = np.meshgrid(g0, g1, indexing="ij")
    ax.plot(P0.ravel(), P1.ravel(), "k.", ms=2)
    ax.plot(*res["initial"][:2], "wo", mfc="none", ms=9, label="start")
    ax.plot(*res["fitted"][:2], "r*", ms=12, label=f"fit ({res['error']:.3g})")
    ax.set(xscale="log", yscale="log", xlabel=res["names"][0], ylabel=res["names"][1],
           title=f"loss landscape ({what})")
    ax.set_xticks(g0, [f"{v:.3g}" for v in g0], minor=False)   # the grid's own values
    ax.set_yticks(g1, [f"{v:.3g}" for v in g1], minor=False)
    ax.set_xticks([], minor=True)
    ax.set_yticks([], minor=True)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _groups(obs, m):
    """How to draw the rows `m` of one quantity: fronts and station heights against t (one
    curve per station), profiles (more stations than times) against x (one curve per time).
    Returns (axis name, [(label, row mask), ...])."""
    if np.all(np.isnan(obs.x[m])):
        return "t", [("", m)]
    xs, ts = np.unique(obs.x[m]), np.unique(obs.t[m])
    if len(ts) < len(xs):
        return "x", [(f"t = {t:g} s", m & (obs.t == t)) for t in ts]
    return "t", [(f"x = {x:g} m", m & (obs.x == x)) for x in xs]


def fit_vs_observed(res, obs, units=None):
    """The figure: one panel per observed quantity, data (dots), the fit (lines), the start
    (dotted), its axis in units[quantity] ({quantity: unit}, observations.units: without it m
    for the heights and fronts, a probe's quantity without a unit)."""
    units = observations.units() if units is None else units
    pred = np.asarray(res["predictions"])
    pred0 = np.asarray(res.get("initial_predictions", pred))
    qs = sorted(set(obs.quantity))
    fig, axes = plt.subplots(1, len(qs), figsize=(4.8 * len(qs), 3.8), constrained_layout=True,
                             squeeze=False)
    for ax, q in zip(axes[0], qs):
        m = np.array([qq == q for qq in obs.quantity])
        along, groups = _groups(obs, m)
        coord = obs.t if along == "t" else obs.x
        for i, (label, k) in enumerate(groups):
            o = np.argsort(coord[k])
            c = f"C{i % 10}"
            ax.plot(coord[k][o], obs.value[k][o], "o", ms=3, c=c, alpha=0.4, label=f"observed {label}")
            ax.plot(coord[k][o], pred[k][o], "-", c=c, lw=1.8, zorder=3, label=f"fitted {label}")
            ax.plot(coord[k][o], pred0[k][o], ":", c=c, lw=1)
        unit = f" ({units[q]})" if q in units else ""
        ax.set(xlabel="t (s)" if along == "t" else "x (m)", ylabel=q + unit, title=q)
        ax.legend(fontsize=7, title="dotted: start", title_fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(f"fitted vs observed: {loss_name(res)} {res['error']:.3g}")
    return fig
