"""What aerotool.sweep.review and aerotool.sweep.plots share: the tool-offset axes' names, the
limits of the summary and the maps, the number formatting."""

from __future__ import annotations

import math

D1, D3 = "tool.tip_offset_frd_m.0", "tool.tip_offset_frd_m.2"
MAX_PANELS = 8
MAX_AXIS_VALUES_LISTED = 12
V_CRIT_LEVELS = (1.0, 2.0, 3.0, 4.0, 6.0, 8.0)


def _pct(xs, q):
    xs = sorted(xs)
    if not xs:
        return None
    k = (len(xs) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _sort_key(v):
    return (0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v))
