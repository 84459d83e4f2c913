"""The end of a fit in words: how well the data determine each parameter, and which of them
they only determine together (from the Gauss-Newton standard errors and correlation)."""
from __future__ import annotations

import math


def identifiability(names, fitted, standard_errors, correlation) -> list[str]:
    lines = []
    for n, v, s in zip(names, fitted, standard_errors):
        if s is None or not math.isfinite(s) or v == 0:
            lines.append(f"{n} = {v:.4g}: its uncertainty is undefined (the data give no "
                         f"information on it at the fitted point)")
            continue
        rel = abs(s / v)
        how = ("well determined by the data" if rel < 0.1 else
               "loosely determined: other values fit nearly as well" if rel < 0.5 else
               "NOT determined by these data: a wide range of values fits as well")
        lines.append(f"{n} = {v:.4g} +- {s:.2g} ({100 * rel:.0f} %): {how}")
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            c = correlation[i][j] if correlation else None
            if c is None or not math.isfinite(c) or abs(c) < 0.7:
                continue
            sense = "raising one and lowering" if c < 0 else "raising both or lowering"
            lines.append(f"{names[i]} and {names[j]} are correlated (r = {c:+.2f}): "
                         f"{sense} the other fits almost as well"
                         + (", so the data fix a combination of them, not each alone"
                            if abs(c) > 0.9 else ""))
    return lines
