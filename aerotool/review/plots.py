"""Review's plots: tip.png, force.png, nu_phase.png, attitude.png, thrust.png from a `RunData`
and its summary (aerotool.review.metrics). The only module of aerotool that imports matplotlib
(Agg figures, no pyplot state), and only when `write_plots` runs.
"""

from __future__ import annotations

import os

from .metrics import (FORCE_RMS_PCT_MAX, TANGENTIAL_RMS_M_MAX, RunData, euler_zyx_deg, summarize,
                      tangential_error_m, tilt_deg)

_PHASE_COLOURS = {"takeoff": "#e8f0fe", "goto": "#eef7ee", "approach": "#fff4e0",
                  "force": "#fde8e8", "retreat": "#f1e8fd", "hold": "#eeeeee",
                  "land": "#e8f7f7", "abort": "#ffd6d6"}


def _figure(rows: int, height: float = 2.4, width: float = 11.0, sharex: bool = True):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, 1.2 + height * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def _bands(ax, phases, label: bool = False):
    span = (phases[-1]["end_s"] - phases[0]["start_s"]) if phases else 0.0
    for p in phases:
        if p["end_s"] > p["start_s"]:
            ax.axvspan(p["start_s"], p["end_s"], color=_PHASE_COLOURS.get(p["phase"], "#f4f4f4"),
                       lw=0, zorder=0)
            if label and p["end_s"] - p["start_s"] >= 0.045 * span:  # no room: no label
                ax.text(0.5 * (p["start_s"] + p["end_s"]), 1.0, p["phase"], ha="center",
                        va="bottom", fontsize=8, color="#555", transform=ax.get_xaxis_transform())


def _switch_times(st):
    to15, to14 = [], []
    law = st["law"]
    for i in range(1, len(law)):
        if law[i] == "force" and law[i - 1] != "force":
            to15.append(float(st["t"][i]))
        elif law[i - 1] == "force" and law[i] == "approach":
            to14.append(float(st["t"][i]))
    return to15, to14


def _mark_switches(ax, to15, to14):
    for i, t in enumerate(to15):
        ax.axvline(t, color="tab:green", ls="--", lw=1.2,
                   label="switch (14)→(15)" if i == 0 else None)
    for i, t in enumerate(to14):
        ax.axvline(t, color="tab:red", ls=":", lw=1.4,
                   label="switch (15)→(14)" if i == 0 else None)


def _legend(ax, **kw):
    """A legend outside the axes, on the right, so that it never hides data."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0.0,
                  **kw)


def _save(fig, out_dir, name) -> str:
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=110)
    return path


def _q_units(kind):
    return {"sphere": ("rad", "rad"), "cylinder": ("rad", "m")}.get(kind, ("m", "m"))


def write_plots(d: RunData, out_dir, summary: dict | None = None) -> list[str]:
    """Write tip.png, force.png, nu_phase.png, attitude.png, thrust.png into out_dir; returns the
    paths of the files written (a plot without data is skipped)."""
    import numpy as np
    from matplotlib.collections import LineCollection

    s = summary or summarize(d)
    tr, st = d.truth, d.status
    phases = s["phases"]
    m = d.mission
    kind = m.surface.kind if m is not None else "plane"
    to15, to14 = _switch_times(st)
    title = f"{s['run'].get('mission') or 'run'} — {os.path.basename(d.path)}"
    if not s["log_complete"]:
        title += "  (log cut short)"
    out = []
    ts = st["t"]
    force_mask = np.array([p == "force" for p in st["phase"]], dtype=bool)

    # 1. tool tip vs desired, surface coordinates
    if len(ts) and np.isfinite(st["q_l"]).any():
        from matplotlib.figure import Figure

        fig = Figure(figsize=(13, 8), layout="constrained")
        gs = fig.add_gridspec(3, 2, width_ratios=(2.2, 1))
        ax = [fig.add_subplot(gs[0, 0])]
        ax.append(fig.add_subplot(gs[1, 0], sharex=ax[0]))
        ax.append(fig.add_subplot(gs[2, 0], sharex=ax[0]))
        axp = fig.add_subplot(gs[:, 1])
        u1, u2 = _q_units(kind)
        for i, (a, u) in enumerate(zip(ax[:2], (u1, u2))):
            _bands(a, phases, label=(i == 0))
            a.plot(ts, st["q_d"][:, i], color="k", ls="--", lw=1.2, label=f"q_d{i + 1} desired")
            a.plot(ts, st["q_l"][:, i], color="tab:blue", lw=1.2, label=f"q_l{i + 1} tool tip")
            a.set_ylabel(f"q{i + 1} ({u})")
            a.tick_params(labelbottom=False)
            _legend(a)
            a.grid(alpha=0.3)
        radius = float(m.surface.radius_m) if m is not None else 1.0
        err = tangential_error_m(st["q_l"], st["q_d"], kind, radius) * 1e3
        _bands(ax[2], phases)
        ax[2].plot(ts, err, color="tab:purple", lw=1.0, label="|q_l − q_d|")
        ax[2].axhline(TANGENTIAL_RMS_M_MAX * 1e3, color="tab:red", ls=":", lw=1,
                      label=f"{TANGENTIAL_RMS_M_MAX * 1e3:g} mm (RMS limit)")
        if force_mask.any() and np.isfinite(err[force_mask]).any():
            top = np.nanmax(err[force_mask])
            ax[2].set_ylim(0, max(1.2 * top, 1.5 * TANGENTIAL_RMS_M_MAX * 1e3))
        ax[2].set_ylabel("tangential error (mm)")
        ax[2].set_xlabel("time (s)")
        _legend(ax[2])
        ax[2].grid(alpha=0.3)
        sel = force_mask if force_mask.any() else np.ones(len(ts), bool)
        axp.plot(st["q_d"][sel, 0], st["q_d"][sel, 1], "k--", lw=1.2, label="desired q_d")
        axp.plot(st["q_l"][sel, 0], st["q_l"][sel, 1], color="tab:blue", lw=1.2,
                 label="tool tip q_l")
        axp.set_xlabel(f"q1 ({u1})")
        axp.set_ylabel(f"q2 ({u2})")
        axp.set_title("path on the surface" + (" (force phase)" if force_mask.any() else ""),
                      fontsize=10)
        axp.legend(fontsize=8)
        axp.grid(alpha=0.3)
        axp.set_aspect("equal", adjustable="datalim")
        fig.suptitle(f"Tool tip vs desired on the {kind} — {title}", fontsize=11)
        out.append(_save(fig, out_dir, "tip.png"))

    # 2. normal force
    if len(ts) or len(tr["t"]):
        fig, ax = _figure(3, height=2.5)
        _bands(ax[0], phases, label=True)
        if len(tr["t"]):
            fh_true = np.sum(tr["n"] * tr["fe"], axis=1)
            ax[0].plot(tr["t"], fh_true, color="0.6", lw=0.8, label="true n·f_e (plant)")
        if len(ts):
            ax[0].plot(ts, st["f_h"], color="tab:blue", lw=1.0, label="f_h (sensor)")
            ax[0].plot(ts, st["f_d"], color="k", ls="--", lw=1.3, label="f_d desired")
        _mark_switches(ax[0], to15, to14)
        ax[0].set_ylabel("normal force (N)")
        _legend(ax[0])
        ax[0].grid(alpha=0.3)
        _bands(ax[1], phases)
        if len(ts):
            e = st["f_h"] - st["f_d"]
            e_plot = np.where(force_mask, e, np.nan)
            ax[1].plot(ts, e_plot, color="tab:purple", lw=0.9, label="f_h − f_d (force phase)")
            f = s["force"]
            if f and f["desired_n"]:
                lim = FORCE_RMS_PCT_MAX / 100 * f["desired_n"]
                ax[1].axhspan(-lim, lim, color="tab:green", alpha=0.12,
                              label=f"±{FORCE_RMS_PCT_MAX:g} % of f_d")
                # scale to the steady window and the band; transients beyond are clipped
                top = 3 * lim
                if f["max_abs_error_n"] is not None:
                    top = max(top, 1.5 * f["max_abs_error_n"])
                if np.nanmax(np.abs(e_plot), initial=0.0) > top:
                    ax[1].text(0.99, 0.03, "transients clipped", transform=ax[1].transAxes,
                               ha="right", fontsize=8, color="0.4")
                ax[1].set_ylim(-top, top)
        _mark_switches(ax[1], to15, to14)
        ax[1].set_ylabel("f_h − f_d (N)")
        _legend(ax[1])
        ax[1].grid(alpha=0.3)
        _bands(ax[2], phases)
        if len(tr["t"]):
            ax[2].plot(tr["t"], tr["h"] * 1e3, color="tab:brown", lw=1.0,
                       label="h, tip to surface")
            ax[2].fill_between(tr["t"], 0, 0.08, where=tr["contact"], color="tab:orange",
                               alpha=0.9, transform=ax[2].get_xaxis_transform(),
                               label="in contact (/truth)", lw=0, step="post")
            ax[2].axhline(0, color="0.3", lw=0.8)
            hmin = np.nanmin(tr["h"]) * 1e3 if np.isfinite(tr["h"]).any() else -1
            ax[2].set_ylim(min(hmin * 1.5, -1.0), max(20.0, -hmin * 4))
        ax[2].set_ylabel("h (mm)")
        ax[2].set_xlabel("time (s)")
        _legend(ax[2])
        ax[2].grid(alpha=0.3)
        fig.suptitle(f"Normal force f_h vs f_d, (14)/(15) switches — {title}", fontsize=11)
        out.append(_save(fig, out_dir, "force.png"))

    # 3. nu1-nu2 phase portrait (the paper's Fig. 4)
    nu = st["nu"]
    if len(ts) and np.isfinite(nu[:, :2]).any():
        from matplotlib.figure import Figure

        fig = Figure(figsize=(8.5, 7.5), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        ok = np.isfinite(nu[:, 0]) & np.isfinite(nu[:, 1])
        x, y, tt = nu[ok, 0], nu[ok, 1], ts[ok]
        r = max(float(np.max(np.abs(np.concatenate([x, y])))) * 1.15, 0.05)
        gamma = None
        if m is not None:
            d1, _d2, d3 = m.tool.tip_offset_frd_m
            gamma = -d1 / d3 if d3 else None
        if gamma:
            sgn = 1.0 if gamma > 0 else -1.0
            ax.axhspan(0, sgn * r, color="tab:green", alpha=0.08, lw=0)
            ax.axhspan(0, -sgn * r, color="tab:red", alpha=0.06, lw=0)
            ax.text(0.02, 0.98 if sgn > 0 else 0.02,
                    f"safe half-plane sign(ν2) = sign(γ), γ = −d1/d3 = {gamma:.2f}",
                    transform=ax.transAxes, va="top" if sgn > 0 else "bottom", fontsize=9,
                    color="darkgreen")
            ax.text(0.98, 0.02 if sgn > 0 else 0.98,
                    "unsafe half-plane (the paper's \"dangerous area\")",
                    transform=ax.transAxes, ha="right", va="bottom" if sgn > 0 else "top",
                    fontsize=9, color="darkred",
                    bbox={"facecolor": "white", "alpha": 0.7, "lw": 0})
        pts = np.column_stack([x, y]).reshape(-1, 1, 2)
        segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
        lc = LineCollection(segs, cmap="viridis", linewidth=1.4)
        lc.set_array(tt[:-1])
        ax.add_collection(lc)
        cb = fig.colorbar(lc, ax=ax)
        cb.set_label("time (s)")
        ax.plot(x[:1], y[:1], "o", color="k", ms=7, label="start")
        ax.plot(x[-1:], y[-1:], "X", color="k", ms=8, label="end")
        for i, t in enumerate(to15):
            j = int(np.searchsorted(tt, t))
            if j < len(tt):
                ax.plot(x[j], y[j], "D", color="tab:red", ms=7,
                        label="contact switch (14)→(15)" if i == 0 else None)
        ax.axhline(0, color="0.4", lw=0.8)
        ax.axvline(0, color="0.4", lw=0.8)
        ax.set_xlim(-r, r)
        ax.set_ylim(-r, r)
        ax.set_aspect("equal")
        ax.set_xlabel("ν1 (rad/s)")
        ax.set_ylabel("ν2 (rad/s)")
        ax.legend(loc="upper right" if (gamma or 1) > 0 else "lower right", fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_title(f"ν1–ν2 phase portrait (cf. the paper's Fig. 4)\n{title}", fontsize=10)
        out.append(_save(fig, out_dir, "nu_phase.png"))

    # 4. attitude and body rates
    if len(tr["t"]):
        fig, ax = _figure(3, height=2.5)
        t = tr["t"]
        tilt = tilt_deg(tr["quat"])
        _bands(ax[0], phases, label=True)
        ax[0].plot(t, tilt, color="tab:red", lw=1.1, label="tilt (body z vs down)")
        top = max(np.nanmax(tilt) * 1.2 if np.isfinite(tilt).any() else 1.0, 1.0)
        if m is not None:
            lim = m.controller.max_tilt_deg
            ax[0].axhline(lim, color="tab:red", ls=":", lw=1,
                          label=f"abort limit {lim:g} deg" + (" (off scale)" if lim > top else ""))
        ax[0].set_ylim(0, top)
        ax[0].set_ylabel("tilt (deg)")
        _legend(ax[0])
        ax[0].grid(alpha=0.3)
        roll, pitch, yaw = euler_zyx_deg(tr["quat"])
        _bands(ax[1], phases)
        ax[1].plot(t, roll, label="roll ψ", lw=1.0)
        ax[1].plot(t, pitch, label="pitch θ", lw=1.0)
        ax[1].plot(t, yaw, label="yaw φ", lw=1.0)
        ax[1].set_ylabel("Euler ZYX (deg)")
        _legend(ax[1])
        ax[1].grid(alpha=0.3)
        _bands(ax[2], phases)
        names = ("p (roll rate)", "q (pitch rate)", "r (yaw rate)")
        for i in range(3):
            line, = ax[2].plot(t, tr["omega"][:, i], lw=1.0, label=f"ω {names[i]}")
            if len(ts):
                ax[2].plot(ts, st["rates_sp"][:, i], lw=0.8, ls="--", color=line.get_color(),
                           alpha=0.8)
        ax[2].plot([], [], "k--", lw=0.8, label="setpoint (dashed)")
        ax[2].set_ylabel("body rates FRD (rad/s)")
        ax[2].set_xlabel("time (s)")
        _legend(ax[2])
        ax[2].grid(alpha=0.3)
        fig.suptitle(f"Attitude and body rates — {title}", fontsize=11)
        out.append(_save(fig, out_dir, "attitude.png"))

    # 5. thrust
    if len(ts) and np.isfinite(st["thrust"]).any():
        fig, ax = _figure(1, height=3.2)
        a = ax[0]
        _bands(a, phases, label=True)
        a.plot(ts, st["thrust"], color="tab:blue", lw=1.0, label="thrust λ")
        if m is not None:
            from aerotool.mission.model import G_M_S2

            mg = m.vehicle.mass_kg * G_M_S2
            a.axhline(mg, color="k", ls="--", lw=1, label=f"hover m g = {mg:.2f} N")
            a.axhline(m.vehicle.max_thrust_n, color="tab:red", ls=":", lw=1,
                      label=f"λ_max = {m.vehicle.max_thrust_n:g} N")
            a.set_ylim(0, 1.05 * max(m.vehicle.max_thrust_n, np.nanmax(st["thrust"])))
        _mark_switches(a, to15, to14)
        a.set_ylabel("collective thrust λ (N)")
        a.set_xlabel("time (s)")
        _legend(a)
        a.grid(alpha=0.3)
        fig.suptitle(f"Thrust — {title}", fontsize=11)
        out.append(_save(fig, out_dir, "thrust.png"))
    return out

