"""`aerotool sweep review DIR [--plots PLOTDIR] [--metric NAME]`: what a sweep's table says.

Text (outcomes, reasons, each metric's median / p90 / max, shares per axis value) and maps (with
Theorem 1 and the escape threshold of (27) on tool-offset axes): docs/DEVNOTES.md "Sweeps".
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from aerotool.errors import UsageError
from aerotool.sweep.common import MAX_AXIS_VALUES_LISTED, _fmt, _pct, _sort_key
from aerotool.sweep.metrics import METRIC_NAMES


def _load(dir_: str):
    from aerotool.sweep import table

    p = Path(dir_)
    path = p / table.RESULTS if p.is_dir() else p
    if not path.is_file():
        raise UsageError(f"{dir_}: no {table.RESULTS} here (the --out directory of a sweep)")
    try:
        rows, definition, version, cols = table.read(path)
    except Exception as e:  # noqa: BLE001 - pyarrow's errors: not a results table
        raise UsageError(f"{path}: not a sweep results table: {e}") from None
    if definition is None:
        raise UsageError(f"{path}: no sweep definition in its metadata (not written by "
                         f"aerotool sweep)")
    return path, rows, definition, version


def summary_lines(rows, definition, version) -> list[str]:
    keys = [a["key"] for a in definition["axes"]]
    out = [f"sweep {definition['name']} ({definition['path']}), base {definition['base']}, "
           f"aerotool {version or 'unknown'}"]
    n = len(rows)
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    seeds = len(definition["seeds"])
    out.append(f"runs: {n} ({len({r['point'] for r in rows})} points x up to {seeds} seeds): "
               + ", ".join(f"{k} {v} ({100 * v / n:.1f} %)" for k, v in sorted(counts.items())))
    reasons: dict[str, int] = {}
    for r in rows:
        if r["outcome"] != "completed" and r.get("reason"):
            k = re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", r["reason"])
            reasons[k] = reasons.get(k, 0) + 1
    if reasons:
        out.append("reasons (not completed), most common first:")
        for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])[:8]:
            out.append(f"  {v:6d}  {k}")
    done = [r for r in rows if r["outcome"] == "completed"]
    if done:
        out.append(f"metrics over the {len(done)} completed runs:   median      p90      max")
        for m in METRIC_NAMES:
            xs = [r[m] for r in done if r.get(m) is not None and math.isfinite(r[m])]
            if xs:
                out.append(f"  {m:<22} {_fmt(_pct(xs, 0.5)):>9} {_fmt(_pct(xs, 0.9)):>8} "
                           f"{_fmt(max(xs)):>8}")
    for k in keys:
        vals = sorted({r[k] for r in rows if r.get(k) is not None}, key=_sort_key)
        if not 1 < len(vals) <= MAX_AXIS_VALUES_LISTED:
            continue
        parts = []
        for v in vals:
            sel = [r for r in rows if r.get(k) == v]
            ok = sum(r["outcome"] == "completed" for r in sel)
            parts.append(f"{_fmt(v)}: {100 * ok / len(sel):.0f} % of {len(sel)}")
        out.append(f"completed by {k}: " + ", ".join(parts))
    return out


def review(dir_: str, plots: str | None = None, metric: str | None = None) -> int:
    path, rows, definition, version = _load(dir_)
    metric = metric or "max_nu_rad_s"
    if metric not in METRIC_NAMES and metric != "wall_s":
        raise UsageError(f"--metric: expected one of {', '.join(METRIC_NAMES)}, "
                         f"wall_s; got {metric!r}")
    for line in summary_lines(rows, definition, version):
        print(line)
    if plots:
        from aerotool.sweep.plots import make_plots

        for f in make_plots(rows, definition, Path(plots), metric):
            print(f"plot: {f}")
    return 0
