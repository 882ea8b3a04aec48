"""The maps of `aerotool sweep review --plots` (the one sweep module that imports matplotlib;
what they show: aerotool.sweep.review's doc)."""

from __future__ import annotations

import math
from pathlib import Path

from aerotool.errors import UsageError
from aerotool.sweep.common import D1, D3, MAX_PANELS, V_CRIT_LEVELS, _fmt, _pct, _sort_key


def _map_axes(rows, keys):
    """The two axes with the most distinct values (first ones on ties), and the rest."""
    nvals = {k: len({r.get(k) for r in rows}) for k in keys}
    numeric = [k for k in keys if all(isinstance(r.get(k), (int, float)) and
                                      not isinstance(r.get(k), bool) for r in rows)]
    order = sorted(numeric, key=lambda k: (-nvals[k], keys.index(k)))
    if len(order) >= 2:
        xy = sorted(order[:2], key=keys.index)
        if xy == [D3, D1] or (D1 in xy and D3 in xy):
            xy = [D1, D3]
        return xy, [k for k in keys if k not in xy]
    return order[:1], [k for k in keys if k not in order[:1]]


def _short(k: str) -> str:
    return {D1: "d1 (tool.tip_offset_frd_m.0), m", D3: "d3 (tool.tip_offset_frd_m.2), m"}.get(k, k)


def make_plots(rows, definition, plot_dir: Path, metric: str) -> list[Path]:
    """The outcome and metric maps (module doc); the PNG files written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = [a["key"] for a in definition["axes"]]
    rows = [r for r in rows]
    if not rows:
        raise UsageError("the table has no rows to plot")
    xy, rest = _map_axes(rows, keys)
    if len(xy) < 2:
        raise UsageError("--plots: the maps need two numeric axes; this sweep has "
                         f"{', '.join(keys)}")
    kx, ky = xy
    combos = sorted({tuple(r.get(k) for k in rest) for r in rows},
                    key=lambda c: tuple(_sort_key(v) for v in c))
    if len(combos) > MAX_PANELS:
        combos, rest = [()], []
    plot_dir.mkdir(parents=True, exist_ok=True)
    grid = definition.get("runs") == "grid"
    written = []
    base_tool = _base_tool(definition)
    for what in ("outcome", metric):
        n = len(combos)
        ncol = min(n, 2 if n <= 4 else 4)
        nrow = math.ceil(n / ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(5.2 * ncol + 0.8, 4.3 * nrow),
                                squeeze=False, constrained_layout=True)
        mappable = None
        vmax = None
        if what != "outcome":
            vals = [r[what] for r in rows if r.get(what) is not None and r["outcome"] != "error"
                    and math.isfinite(r[what])]
            vmax = _pct(vals, 0.98) if vals else 1.0
        for i, combo in enumerate(combos):
            ax = axs[i // ncol][i % ncol]
            sel = [r for r in rows if tuple(r.get(k) for k in rest) == combo]
            xs = sorted({r[kx] for r in sel})
            ys = sorted({r[ky] for r in sel})
            cells: dict = {}
            for r in sel:
                cells.setdefault((r[kx], r[ky]), []).append(r)

            def value(group):
                if what == "outcome":
                    return sum(g["outcome"] == "completed" for g in group) / len(group)
                v = [g[what] for g in group if g.get(what) is not None and
                     g["outcome"] != "error" and math.isfinite(g[what])]
                return float(np.median(v)) if v else float("nan")

            cmap = "RdYlGn" if what == "outcome" else "viridis"
            vmin, vmx = (0.0, 1.0) if what == "outcome" else (0.0, vmax)
            if grid:
                Z = np.full((len(ys), len(xs)), np.nan)
                for (x, y), g in cells.items():
                    Z[ys.index(y), xs.index(x)] = value(g)
                mappable = ax.pcolormesh(_edges(xs), _edges(ys), Z, cmap=cmap, vmin=vmin,
                                         vmax=vmx, shading="flat")
            else:
                pts = [(x, y, value(g)) for (x, y), g in cells.items()]
                mappable = ax.scatter([p[0] for p in pts], [p[1] for p in pts],
                                      c=[p[2] for p in pts], cmap=cmap, vmin=vmin, vmax=vmx,
                                      s=28, edgecolors="none")
            _analytic(ax, kx, ky, xs, ys, base_tool)
            ax.set_xlabel(_short(kx))
            ax.set_ylabel(_short(ky))
            title = ", ".join(f"{k.split('.', 1)[1]} = {_fmt(v)}" for k, v in zip(rest, combo))
            ax.set_title(title or definition["name"], fontsize=9)
        for j in range(len(combos), nrow * ncol):
            axs[j // ncol][j % ncol].set_visible(False)
        label = ("share of runs completed" if what == "outcome"
                 else f"{what} (median over the runs)")
        fig.colorbar(mappable, ax=axs, shrink=0.8, label=label)
        fig.suptitle(f"sweep {definition['name']}: {label}", fontsize=10)
        out = plot_dir / f"{what}.png"
        fig.savefig(out, dpi=90)
        plt.close(fig)
        written.append(out)
    return written


def _edges(vals):
    v = [float(x) for x in vals]
    if len(v) == 1:
        return [v[0] - 0.5, v[0] + 0.5]
    mids = [(a + b) / 2 for a, b in zip(v, v[1:])]
    return [v[0] - (mids[0] - v[0])] + mids + [v[-1] + (v[-1] - mids[-1])]


def _base_tool(definition):
    try:
        from aerotool.mission.model import parse_mission

        m = parse_mission(definition["base_text"], definition["base"])
        return tuple(m.tool.tip_offset_frd_m)
    except Exception:  # noqa: BLE001 - an old or foreign table: no overlay
        return None


def _analytic(ax, kx, ky, xs, ys, base_tool) -> None:
    """Theorem 1's boundary and the planar escape threshold on tool-offset axes (module doc)."""
    import numpy as np

    from aerotool.offboard.internal_dynamics import planar_escape_pitch_rate

    if ky == D3 and min(ys) <= 0 <= max(ys):
        ax.axhline(0.0, color="k", lw=1.6)
        if max(ys) > 0:
            ax.text(0.02, 0.97, "d3 > 0: Theorem 1's necessary condition (d3 < 0) fails",
                    transform=ax.transAxes, fontsize=7, va="top",
                    bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})
    if kx == D3 and min(xs) <= 0 <= max(xs):
        ax.axvline(0.0, color="k", lw=1.6)
    if {kx, ky} != {D1, D3} or base_tool is None or abs(base_tool[1]) > 1e-9:
        return
    ex, ey = _edges(xs), _edges(ys)
    gx = np.linspace(ex[0], ex[-1], 121)
    gy = np.linspace(ey[0], ey[-1], 121)
    V = np.full((len(gy), len(gx)), np.nan)
    for i, d3 in enumerate(gy):
        if d3 >= -1e-6:
            continue                       # d3 > 0: level is a saddle, v_crit = 0
        for j, d1 in enumerate(gx):
            if abs(d1) < 1e-9:
                continue
            v = planar_escape_pitch_rate((d1, 0.0, d3))
            V[i, j] = np.nan if v is None else v
    if np.isfinite(V).any():
        cs = ax.contour(gx, gy, V, levels=list(V_CRIT_LEVELS), colors="white", linewidths=0.9,
                        linestyles="--")
        # label each line where the lines are apart (they crowd toward d3 = 0, where v_crit -> 0)
        low = gy < gy[0] + 0.7 * (min(0.0, gy[-1]) - gy[0])
        spots = []
        for lv in V_CRIT_LEVELS:
            err = np.abs(np.where(low[:, None], V, np.nan) - lv)
            if np.isfinite(err).any():
                i, j = np.unravel_index(np.nanargmin(err), err.shape)
                if err[i, j] < 0.05 * lv:
                    spots.append((gx[j], gy[i]))
        if spots:
            ax.clabel(cs, fmt=lambda v: f"{v:g}", fontsize=7, manual=spots)
        ax.text(0.98, 0.03, "dashed: planar escape threshold v_crit, rad/s",
                transform=ax.transAxes, fontsize=7, ha="right",
                bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})
