"""Pictures of a fit: loss history, fitted vs observed, landscape."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def all(res, obs, out):
    out = Path(out)
    h = res["history"]
    fig, ax = plt.subplots(figsize=(5.5, 3.8), constrained_layout=True)
    ax.semilogy([r["iter"] for r in h], [r["error"] for r in h], "o-", label="error")
    ax.semilogy([r["iter"] for r in h], [r["grad_norm"] for r in h], "s--", label="|grad|")
    ax.set(xlabel="iteration", title=f"{res['method']} fit of {', '.join(res['names'])}")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.savefig(out / "loss_history.png", dpi=120)
    plt.close(fig)

    pred = np.asarray(res["predictions"])
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    for q in sorted(set(obs.quantity)):
        m = np.array([qq == q for qq in obs.quantity])
        xs = np.unique(obs.x[m][~np.isnan(obs.x[m])]) if q.endswith(("height", "surface")) else [np.nan]
        for x in xs:
            k = m & ((obs.x == x) if not np.isnan(x) else True)
            lab = f"{q}" + (f" x = {x:g}" if not np.isnan(x) else "")
            line, = ax.plot(obs.t[k], obs.value[k], "o", ms=3, label=f"observed {lab}")
            order = np.argsort(obs.t[k])
            ax.plot(obs.t[k][order], pred[k][order], "-", c=line.get_color(), label=f"fitted {lab}")
    ax.set(xlabel="t (s)", ylabel="m", title=f"fitted vs observed (error {res['error']:.3g})")
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
    fig.savefig(out / "fit_vs_observed.png", dpi=120)
    plt.close(fig)

    if "landscape" in res:
        L = res["landscape"]
        fig, ax = plt.subplots(figsize=(5.5, 4.5), constrained_layout=True)
        cs = ax.contourf(L["values_0"], L["values_1"], np.log10(np.asarray(L["error"]).T), 20)
        fig.colorbar(cs, ax=ax, label="log10 error")
        ax.plot(*res["fitted"][:2], "r*", ms=12, label="fit")
        ax.set(xscale="log", yscale="log", xlabel=res["names"][0], ylabel=res["names"][1],
               title="loss landscape")
        ax.legend()
        fig.savefig(out / "landscape.png", dpi=120)
        plt.close(fig)
