"""The end of a fit in words: how well the data determine each parameter, and which of them
they only determine together (from the Gauss-Newton standard errors and correlation)."""
from __future__ import annotations

import math


AT_BOUND = 1e-3  # relative distance to a bound within which a fitted value sits on it


def identifiability(names, fitted, standard_errors, correlation, bounds=None,
                    started_global=False) -> list[str]:
    """One line per parameter (how well the data determine it) and per strongly correlated
    pair. bounds: [[lo, hi]] per name; a value on a bound is said to be there (the fit was
    stopped by the box, not by the data, and a Gauss-Newton standard error assumes no box), and
    one within a standard error of a bound is said to be near it. Either line names --start
    global for another minimum, unless the fit already started from that grid."""
    elsewhere = "" if started_global else ", or look for another minimum with --start global"
    lines = []
    for k, (n, v, s) in enumerate(zip(names, fitted, standard_errors)):
        lo, hi = bounds[k] if bounds is not None else (None, None)
        side = ("upper" if hi is not None and v >= hi * (1 - AT_BOUND) else
                "lower" if lo is not None and v <= lo * (1 + AT_BOUND) else None)
        if side:
            lines.append(f"{n} = {v:.4g}: at its {side} bound (the box {lo:.4g}..{hi:.4g}): the "
                         f"fit stopped there, not where the data put it, and its standard error "
                         f"means nothing; widen it with --bounds {n}=LO:HI{elsewhere}")
            continue
        if s is None or not math.isfinite(s) or v == 0:
            lines.append(f"{n} = {v:.4g}: its uncertainty is undefined (the data give no "
                         f"information on it at the fitted point)")
            continue
        rel = abs(s / v)
        how = ("well determined by the data" if rel < 0.1 else
               "loosely determined: other values fit nearly as well" if rel < 0.5 else
               "NOT determined by these data: a wide range of values fits as well")
        near = ("upper", hi) if hi is not None and v + s >= hi else (
            ("lower", lo) if lo is not None and v - s <= lo else None)
        if near:   # the box may be what holds it: the data alone might move it past the bound
            how += (f"; but within one standard error of its {near[0]} bound {near[1]:.4g}: "
                    f"the box may be holding it (widen it with --bounds {n}=LO:HI to "
                    f"see{elsewhere})")
        lines.append(f"{n} = {v:.4g} +- {s:.2g} ({100 * rel:.0f} %): {how}")
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            c = correlation[i][j] if correlation else None
            if c is None or not math.isfinite(c) or abs(c) < 0.7:
                continue
            sense = ("raising one and lowering the other" if c < 0 else
                     "raising or lowering both together")
            lines.append(f"{names[i]} and {names[j]} are correlated (r = {c:+.2f}): "
                         f"{sense} fits almost as well"
                         + (", so the data fix a combination of them, not each alone"
                            if abs(c) > 0.9 else ""))
    return lines
