"""Review's text: the summary dict of aerotool.review.metrics as the human-readable lines
(`format_summary`) or one JSON object (`to_json`). Formatting only: every number shown comes
from the summary (the line `events` counts the warnings and errors it lists).
"""

from __future__ import annotations

import json
import math

from .metrics import FORCE_RMS_PCT_MAX, TANGENTIAL_RMS_M_MAX


def to_json(summary: dict) -> str:
    """The summary as one line of JSON (NaN / inf -> null)."""
    return json.dumps(_json_safe(summary), allow_nan=False)


def _json_safe(x):
    """NaN / inf -> None everywhere (JSON has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x



def _fmt(x, spec: str, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:{spec}}{unit}"



def format_summary(s: dict, max_events: int = 40) -> str:
    """The human-readable summary."""
    L = []
    r = s["run"]
    L.append(f"aerotool review: {s['log']}")
    bits = [r.get("mission") or "unknown mission"]
    extra = []
    if r.get("seed"):
        extra.append(f"seed {r['seed']}")
    if r.get("mode"):
        extra.append(r["mode"])
    if r.get("aerotool_version"):
        extra.append(f"aerotool {r['aerotool_version']}")
    if r.get("git_commit"):
        extra.append(f"commit {r['git_commit'][:10]}")
    L.append(f"  mission     {bits[0]}" + (f" ({', '.join(extra)})" if extra else ""))
    if s["log_complete"]:
        L.append("  log         complete")
    else:
        L.append(f"  log         CUT SHORT: {s['cut_short']}")
        L.append("              (the numbers cover what the log holds; `aerotool review LOG "
                 "--repair OUT` writes a clean copy)")
    L.append(f"  duration    {_fmt(s['duration_s'], '.3f', ' s')}   (t = "
             f"{_fmt(s['start_s'], '.3f')} .. {_fmt(s['end_s'], '.3f')} s; "
             f"{s['samples']['truth']} truth, {s['samples']['status']} status samples)")
    if s["phases"]:
        for i, p in enumerate(s["phases"]):
            head = "  phases      " if i == 0 else "              "
            L.append(f"{head}{p['phase']:<10} {p['start_s']:8.3f} -> {p['end_s']:8.3f} s  "
                     f"({p['duration_s']:.3f} s)")
    else:
        L.append("  phases      none (no /offboard/status)")
    c = s["contact"]
    L.append(f"  contact     first touch {_fmt(c['first_touch_s'], '.3f', ' s')}, in contact "
             f"{c['time_in_contact_s']:.3f} s, {c['contact_losses']} contact loss"
             f"{'es' if c['contact_losses'] != 1 else ''} after the first touch; law switches "
             f"(14)->(15) x{c['switches_to_force']}, (15)->(14) x{c['switches_to_approach']}")
    f = s["force"]
    if f is None:
        L.append("  force       no force phase")
    else:
        L.append(f"  force       f_d {_fmt(f['desired_n'], '.3f', ' N')}; steady "
                 f"{_fmt(f['steady_start_s'], '.3f')} .. {_fmt(f['steady_end_s'], '.3f')} s "
                 f"({f['samples']} samples)")
        L.append(f"              true force RMS error {_fmt(f['truth_rms_error_n'], '.4f', ' N')} "
                 f"({_fmt(f.get('truth_rms_error_pct'), '.2f', ' %')} of f_d)"
                 + (" <- the verdict's bar" if f.get("judged") == "truth" else ""))
        noise = f.get("sensor_noise_n")
        fd = f["desired_n"]
        noise_txt = ("" if noise is None else
                     f"; sensor noise [sensors] force_noise_n = {noise:g} N"
                     + (f" ({100.0 * noise / fd:.2f} % of f_d)" if fd else ""))
        L.append(f"              sensor: mean f_h {_fmt(f['mean_n'], '.3f', ' N')}, RMS error "
                 f"{_fmt(f['rms_error_n'], '.4f', ' N')} ({_fmt(f['rms_error_pct'], '.2f', ' %')}"
                 f" of f_d), max |error| {_fmt(f['max_abs_error_n'], '.4f', ' N')}{noise_txt}")
    tg = s["tangential"]
    L.append("  tangential  " + ("n/a" if tg is None else
                                 f"RMS |q_l - q_d| {tg['rms_error_m'] * 1e3:.2f} mm, max "
                                 f"{tg['max_error_m'] * 1e3:.2f} mm (force phase, "
                                 f"{tg['samples']} samples)"))
    a = s["attitude"]
    L.append(f"  attitude    max tilt {_fmt(a['max_tilt_deg'], '.2f', ' deg')} at "
             f"{_fmt(a['max_tilt_t_s'], '.3f', ' s')}, max |omega| "
             f"{_fmt(a['max_rate_rad_s'], '.3f', ' rad/s')} at "
             f"{_fmt(a['max_rate_t_s'], '.3f', ' s')}")
    th = s["thrust"]
    L.append("  thrust      " + ("n/a" if th is None else
                                 f"{th['min_n']:.2f} .. {th['max_n']:.2f} N (mean "
                                 f"{th['mean_n']:.2f} N)"))
    lk = s.get("link")
    if lk is not None:
        parts = []
        for d in ("up", "down"):
            x = lk[d]
            parts.append(f"{d} {x['lost_pct']:.1f} % of {x['sent']} lost"
                         + (f", {x['duplicated']} duplicated" if x["duplicated"] else "")
                         + (f", {x['reordered']} reordered" if x["reordered"] else ""))
        L.append("  link        faults: " + "; ".join(parts)
                 + f"; latency compensated {lk['compensated_ms']:g} ms")
    sat = s.get("saturation")
    if sat is not None:
        bits = [f"{k} {v:g}" for k, v in sat["counters"].items()]
        bits += [f"{k} x{n}" for k, n in sat["events"].items()]
        first = sat.get("first_event_s")
        L.append("  saturation  " + ", ".join(bits)
                 + (f" (first event at {first:.3f} s)" if first is not None else ""))
        share = sat.get("force_phase_pct")
        if share:
            L.append("              force phase at the limit: "
                     + ", ".join(f"{a} {v:.1f} %" for a, v in share.items()))
    ev = s["events"]
    nwarn = sum(1 for e in ev if e["level"] == "WARNING")
    nerr = sum(1 for e in ev if e["level"] in ("ERROR", "FATAL"))
    L.append(f"  events      {len(ev)} ({nwarn} warnings, {nerr} errors)")
    for e in ev[:max_events]:
        src = f" [{e['source']}]" if e["source"] else ""
        L.append(f"    {e['t_s']:9.3f} s  {e['level']:<7} {e['name']:<14} {e['text']}{src}")
    if len(ev) > max_events:
        L.append(f"    ... and {len(ev) - max_events} more (--json lists all)")
    fs = s["failsafes"]
    L.append("  failsafes   " + ("none" if not fs else
                                 "; ".join(f"{e['t_s']:.3f} s {e['name']}: {e['text']}"
                                           for e in fs)))
    L.append(f"  outcome     {s['outcome']}")
    if s["verdict"] == "PASS":
        truth = f.get("judged") == "truth"
        pct = f["truth_rms_error_pct"] if truth else f["rms_error_pct"]
        L.append(f"  verdict     PASS ({'true ' if truth else ''}force RMS {pct:.2f} % <= "
                 f"{FORCE_RMS_PCT_MAX:g} %, tangential RMS {tg['rms_error_m'] * 1e3:.2f} mm <= "
                 f"{TANGENTIAL_RMS_M_MAX * 1e3:g} mm)")
    else:
        L.append(f"  verdict     FAIL: {'; '.join(s['reasons'])}")
    for p in s.get("plots", []):
        L.append(f"  plot        {p}")
    return "\n".join(L)


