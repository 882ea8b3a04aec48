"""`aerotool review LOG [--plots DIR] [--json] [--repair OUT]`: a run's MCAP log summarised.

Like PX4 Flight Review: reads /truth, /offboard/status and /events (LOG.md) and the run's
attachment `mission.toml`; prints a summary (with --json the same as one JSON object); with
--plots writes PNGs (tip.png, force.png, nu_phase.png, attitude.png, thrust.png); with --repair
first writes a clean copy of a log that was cut short and reviews that. Exit 0 whatever the
verdict; a missing or unreadable log is one line and exit 2. A log cut short (killed writer,
truncated bytes, a merged part cut short, a repaired copy) is reviewed up to where it ends and
the summary says so. `load_summary(path)` / `format_summary(summary)` serve `aerotool fly`.

Definitions
- Force phase: the /offboard/status samples whose `phase` is "force"; it ends where the next
  phase starts. f_d's final value is its maximum over the force phase; the *steady window* is the
  force-phase samples where f_d has reached it (f_d >= final * (1 - 1e-6)).
- Force error: f_h - f_d with f_h = `force_normal_n` (the sensor, as the controller saw it) over
  the steady window; `truth_rms_error_n` is the same with the true normal force
  n . f_e (/truth) over the steady window's time span.
- Tangential error |q_l - q_d| over the force phase, in metres: plane (m, m) as is; sphere
  (polar, azimuth rad) -> (r dvt, r sin vt dvp); cylinder (azimuth rad, m) -> (r dvp, dz).
- Time in contact: sum of the /truth sample intervals that start in contact. Contact losses:
  in_contact falling edges after the first touch and before the force phase ends (the retreat's
  deliberate lift-off is not a loss).
- Tilt: angle between body z and world down, from the quaternion; |omega| from /truth.
- Failsafes: events whose name starts with "failsafe" or is offboard_loss, abort, escape,
  collision or hard_landing. Outcome: the text of the last event named "outcome" or
  "mission_end" (completed when it starts with completed / complete / success / succeeded /
  done / ok / pass, e.g. "completed" vs "aborted: <reason>"); without one, from the last phase
  (completed only if it is "done" or the mission's final phase, the log is complete and no
  failsafe fired).
- Verdict PASS when completed, no failsafe, and force RMS error <= 2 % of f_d and tangential
  RMS <= 5 mm; otherwise FAIL with the reasons.

JSON keys (times in s of simulated time; null when not available)
  log, log_complete (bool), cut_short (why the data ends early, or null),
  run {mission, seed, mode, aerotool_version, git_commit}, mission_parsed (bool), surface_kind,
  duration_s, start_s, end_s, samples {truth, status, events},
  phases [{phase, start_s, end_s, duration_s}],
  contact {first_touch_s, time_in_contact_s, contact_losses, switches_to_force,
           switches_to_approach},
  force {desired_n, steady_start_s, steady_end_s, samples, mean_n, rms_error_n, rms_error_pct,
         max_abs_error_n, truth_rms_error_n} | null,
  tangential {rms_error_m, max_error_m, samples} | null,
  attitude {max_tilt_deg, max_tilt_t_s, max_rate_rad_s, max_rate_t_s},
  thrust {min_n, max_n, mean_n} | null,
  events [{t_s, level, name, text, source}], failsafes [same],
  outcome (str, e.g. "completed" or "aborted: <reason>"), completed (bool),
  outcome_source ("event" | "last_phase"),
  verdict ("PASS" | "FAIL"), reasons [str], thresholds {force_rms_pct, tangential_rms_m},
  link (null on a perfect link) {up, down: {sent, lost, lost_pct, duplicated, reordered,
  delivered}, compensated_ms: the latency the offboard predicted over},
  plots [paths] (only with --plots).
"""

from __future__ import annotations

import json
import math
import os
import sys

FORCE_RMS_PCT_MAX = 2.0
TANGENTIAL_RMS_M_MAX = 0.005
FAILSAFE_NAMES = ("offboard_loss", "abort", "escape", "collision", "hard_landing")
OUTCOME_NAMES = ("outcome", "mission_end")
COMPLETED_WORDS = ("completed", "complete", "success", "succeeded", "done", "ok", "pass",
                   "passed")
LEVEL_NAMES = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
TOPICS = ("/truth", "/offboard/status", "/events", "/plant/counters", "/offboard/counters")


def add_arguments(p) -> None:
    p.add_argument("log", help="the run's MCAP log (logs/<mission>-<time>.mcap)")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR (created if needed)")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object (keys: see the module doc)")
    p.add_argument("--repair", metavar="OUT",
                   help="first write a clean, complete copy of LOG (e.g. a run that was killed) "
                        "to OUT, then review that copy")


def load_summary(path) -> dict:
    """The summary of a log file (raises wirelog.log.LogError for a missing / non-MCAP file)."""
    return summarize(load_run(path))


def run(args) -> int:
    from aerotool.cli import UsageError
    from wirelog.log import LogError, repair

    path = args.log
    try:
        if getattr(args, "repair", None):
            res = repair(args.log, args.repair)
            print(f"aerotool review: {args.log}: {res['status'][os.path.basename(args.log)]}; "
                  f"{res['messages']} messages written to {args.repair}", file=sys.stderr)
            path = args.repair
        data = load_run(path)
    except LogError as e:
        raise UsageError(str(e)) from None
    summary = summarize(data)
    if args.plots:
        try:
            os.makedirs(args.plots, exist_ok=True)
        except OSError as e:
            raise UsageError(f"{args.plots}: cannot create the plot folder: "
                             f"{e.strerror or e}") from None
        summary["plots"] = write_plots(data, args.plots, summary)
    if args.json:
        print(json.dumps(_json_safe(summary), allow_nan=False))
    else:
        print(format_summary(summary))
    return 0


# ---------------------------------------------------------------------------------------------
# loading


class RunData:
    """The arrays review works on (numpy, NaN where the log had null)."""

    def __init__(self):
        self.path = ""
        self.truncated = False
        self.problem = None
        self.parts_cut_short: list[str] = []
        self.merge_status: dict[str, str] = {}
        self.repair_status: str | None = None
        self.run_meta: dict[str, str] = {}
        self.mission = None
        self.mission_error = None
        self.truth: dict = {}
        self.status: dict = {}
        self.events: list[dict] = []
        self.counters: dict[str, dict] = {}      # /plant/counters, /offboard/counters (last)
        self.status_lead_us: list[int] = []      # controller time - sample time (prediction)
        self.first_ns = None
        self.last_ns = None


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def _vec(v, n: int) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        return [float("nan")] * n
    return [float("nan") if x is None else float(x) for x in v]


def load_run(path) -> RunData:
    """Read a run log into arrays. Raises wirelog.log.LogError for a missing / non-MCAP file."""
    import numpy as np

    from wirelog.log import read_log

    reader = read_log(path, topics=TOPICS)
    d = RunData()
    d.path = str(path)
    tr = {k: [] for k in ("t", "pos", "vel", "quat", "omega", "tip", "tipvel", "fe", "h", "n",
                          "contact", "collision")}
    st = {k: [] for k in ("t", "phase", "law", "f_d", "f_h", "q_l", "q_d", "nu", "thrust",
                          "rates_sp")}
    first = last = None
    for topic, t_ns, m, _schema in reader:
        if not isinstance(m, dict):
            continue
        first = t_ns if first is None else min(first, t_ns)
        last = t_ns if last is None else max(last, t_ns)
        if topic == "/truth":
            t = m.get("t_s")
            tr["t"].append(t_ns * 1e-9 if t is None else float(t))
            tr["pos"].append(_vec(m.get("position_ned_m"), 3))
            tr["vel"].append(_vec(m.get("velocity_ned_m_s"), 3))
            tr["quat"].append(_vec(m.get("quaternion_wxyz"), 4))
            tr["omega"].append(_vec(m.get("body_rates_frd_rad_s"), 3))
            tr["tip"].append(_vec(m.get("tool_tip_ned_m"), 3))
            tr["tipvel"].append(_vec(m.get("tool_tip_velocity_ned_m_s"), 3))
            tr["fe"].append(_vec(m.get("contact_force_ned_n"), 3))
            tr["h"].append(_num(m.get("h_m")))
            tr["n"].append(_vec(m.get("surface_normal_ned"), 3))
            tr["contact"].append(bool(m.get("in_contact")))
            tr["collision"].append(bool(m.get("collision")))
        elif topic in ("/plant/counters", "/offboard/counters"):
            d.counters[topic] = m
        elif topic == "/offboard/status":
            t = m.get("t_s")
            st["t"].append(t_ns * 1e-9 if t is None else float(t))
            if isinstance(t, (int, float)) and math.isfinite(t):
                d.status_lead_us.append(int(round(t * 1e6 - t_ns / 1e3)))
            st["phase"].append(str(m.get("phase") or ""))
            st["law"].append(str(m.get("law") or ""))
            st["f_d"].append(_num(m.get("force_desired_n")))
            st["f_h"].append(_num(m.get("force_normal_n")))
            st["q_l"].append(_vec(m.get("q_l_m"), 2))
            st["q_d"].append(_vec(m.get("q_d_m"), 2))
            st["nu"].append(_vec(m.get("nu"), 3))
            st["thrust"].append(_num(m.get("thrust_n")))
            st["rates_sp"].append(_vec(m.get("rates_sp_frd_rad_s"), 3))
        elif topic == "/events":
            ts = m.get("timestamp") or {}
            try:
                t = float(ts["sec"]) + float(ts["nsec"]) * 1e-9
            except (KeyError, TypeError, ValueError):
                t = t_ns * 1e-9
            lv = m.get("level")
            lv = int(lv) if isinstance(lv, (int, float)) and 0 <= lv <= 5 else 0
            d.events.append({"t_s": t, "level": LEVEL_NAMES[lv], "name": str(m.get("name", "")),
                             "text": str(m.get("message", "")), "source": str(m.get("file", ""))})
    d.first_ns, d.last_ns = first, last
    d.truncated, d.problem = reader.truncated, reader.problem
    d.parts_cut_short = reader.parts_cut_short
    md = reader.metadata
    d.merge_status = {k[5:]: v for k, v in md.get("merge", {}).items() if k.startswith("part:")}
    d.run_meta = dict(md.get("run", {}))
    d.repair_status = md.get("repair", {}).get("status")
    text = reader.attachments.get("mission.toml")
    if text is not None:
        from mission.model import MissionError, parse_mission

        try:
            d.mission = parse_mission(text.decode("utf-8"), "mission.toml (log attachment)")
        except (MissionError, UnicodeDecodeError) as e:
            d.mission_error = str(e)

    def arr(v, width=None):
        a = np.asarray(v, dtype=float)
        if width and a.size == 0:
            a = a.reshape(0, width)
        return a

    d.truth = {"t": arr(tr["t"]), "pos": arr(tr["pos"], 3), "vel": arr(tr["vel"], 3),
               "quat": arr(tr["quat"], 4), "omega": arr(tr["omega"], 3), "tip": arr(tr["tip"], 3),
               "tipvel": arr(tr["tipvel"], 3), "fe": arr(tr["fe"], 3), "h": arr(tr["h"]),
               "n": arr(tr["n"], 3), "contact": np.asarray(tr["contact"], dtype=bool),
               "collision": np.asarray(tr["collision"], dtype=bool)}
    d.status = {"t": arr(st["t"]), "phase": st["phase"], "law": st["law"], "f_d": arr(st["f_d"]),
                "f_h": arr(st["f_h"]), "q_l": arr(st["q_l"], 2), "q_d": arr(st["q_d"], 2),
                "nu": arr(st["nu"], 3), "thrust": arr(st["thrust"]),
                "rates_sp": arr(st["rates_sp"], 3)}
    return d


# ---------------------------------------------------------------------------------------------
# numbers


def _fin(x):
    """A JSON-safe float (None for NaN / inf / None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def phases_of(t, phase) -> list[dict]:
    """[{phase, start_s, end_s, duration_s}] from the per-sample phase names (a phase ends where
    the next one starts; the last one at its last sample)."""
    out = []
    for i, p in enumerate(phase):
        if not out or out[-1]["phase"] != p:
            if out:
                out[-1]["end_s"] = float(t[i])
            out.append({"phase": p, "start_s": float(t[i]), "end_s": float(t[i])})
        elif i == len(phase) - 1:
            out[-1]["end_s"] = float(t[i])
    if out and len(phase):
        out[-1]["end_s"] = max(out[-1]["end_s"], float(t[len(phase) - 1]))
    for ph in out:
        ph["duration_s"] = ph["end_s"] - ph["start_s"]
    return out


def euler_zyx_deg(quat):
    """(roll, pitch, yaw) in degrees, ZYX (yaw-pitch-roll), from (N, 4) wxyz quaternions."""
    import numpy as np

    q = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.degrees(roll), np.degrees(pitch), np.degrees(yaw)


def tilt_deg(quat):
    """Angle between body z and world down, degrees, from (N, 4) wxyz quaternions."""
    import numpy as np

    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    r33 = (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)
    return np.degrees(np.arccos(np.clip(r33, -1.0, 1.0)))


def tangential_error_m(q_l, q_d, kind: str = "plane", radius_m: float = 1.0):
    """|q_l - q_d| in metres per sample for a surface kind (see the module doc)."""
    import numpy as np

    dq = q_l - q_d
    if kind == "sphere":
        dvt = np.angle(np.exp(1j * dq[:, 0]))
        dvp = np.angle(np.exp(1j * dq[:, 1]))
        return np.hypot(radius_m * dvt, radius_m * np.sin(q_l[:, 0]) * dvp)
    if kind == "cylinder":
        dvp = np.angle(np.exp(1j * dq[:, 0]))
        return np.hypot(radius_m * dvp, dq[:, 1])
    return np.hypot(dq[:, 0], dq[:, 1])


def _json_safe(x):
    """NaN / inf -> None everywhere (JSON has no NaN)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def _event_list(events):
    return [dict(e) for e in events]


def _is_failsafe(name: str) -> bool:
    n = name.lower()
    return n.startswith("failsafe") or n in FAILSAFE_NAMES


def summarize(d: RunData) -> dict:
    """The review summary (a JSON-safe dict; keys in the module doc)."""
    import numpy as np

    tr, st = d.truth, d.status
    s: dict = {"log": d.path}
    cut = []
    if d.truncated:
        cut.append(d.problem or "cut short")
    for part in d.parts_cut_short:
        cut.append(f"part {part}: {d.merge_status.get(part, 'cut short')}")
    if d.repair_status and d.repair_status != "complete":
        cut.append(f"repaired copy of a log that was {d.repair_status}")
    s["log_complete"] = not cut
    s["cut_short"] = "; ".join(cut) if cut else None
    s["run"] = {k: d.run_meta.get(k) for k in ("mission", "seed", "mode", "aerotool_version",
                                               "git_commit")}
    m = d.mission
    s["mission_parsed"] = m is not None
    kind = m.surface.kind if m is not None else "plane"
    s["surface_kind"] = kind if m is not None else None
    if m is not None and not s["run"].get("mission"):
        s["run"]["mission"] = m.meta.name

    times = [x for x in (d.first_ns, d.last_ns) if x is not None]
    start = d.first_ns * 1e-9 if times else None
    end = d.last_ns * 1e-9 if times else None
    if len(tr["t"]):
        start, end = float(np.nanmin(tr["t"])), float(np.nanmax(tr["t"]))
    s["start_s"], s["end_s"] = _fin(start), _fin(end)
    s["duration_s"] = _fin(end - start) if times else None
    s["samples"] = {"truth": int(len(tr["t"])), "status": int(len(st["t"])),
                    "events": len(d.events)}

    # phases
    phases = phases_of(st["t"], st["phase"])
    s["phases"] = phases
    force_ph = [p for p in phases if p["phase"] == "force"]
    is_force = np.array([p == "force" for p in st["phase"]], dtype=bool)
    force_end = None
    if force_ph:
        last_force = max(i for i, p in enumerate(phases) if p["phase"] == "force")
        force_end = phases[last_force]["end_s"]

    # contact
    c = tr["contact"]
    tt = tr["t"]
    contact = {"first_touch_s": None, "time_in_contact_s": 0.0, "contact_losses": 0}
    if len(tt):
        if len(tt) > 1:
            dt = np.diff(tt)
            contact["time_in_contact_s"] = float(np.sum(dt[c[:-1]]))
        if c.any():
            i0 = int(np.argmax(c))
            contact["first_touch_s"] = float(tt[i0])
            falls = np.nonzero(c[i0:-1] & ~c[i0 + 1:])[0] + i0 + 1
            if force_end is not None:
                falls = falls[tt[falls] < force_end]
            contact["contact_losses"] = int(len(falls))
    law = st["law"]
    contact["switches_to_force"] = sum(1 for a, b in zip(law, law[1:])
                                       if b == "force" and a != "force")
    contact["switches_to_approach"] = sum(1 for a, b in zip(law, law[1:])
                                          if a == "force" and b == "approach")
    s["contact"] = contact

    # force
    s["force"] = None
    if is_force.any():
        fd = st["f_d"][is_force]
        fh = st["f_h"][is_force]
        tf = st["t"][is_force]
        fd_final = float(np.nanmax(fd)) if np.isfinite(fd).any() else float("nan")
        steady = np.isfinite(fd) & (fd >= fd_final * (1 - 1e-6)) & np.isfinite(fh)
        f = {"desired_n": _fin(fd_final), "steady_start_s": None, "steady_end_s": None,
             "samples": int(steady.sum()), "mean_n": None, "rms_error_n": None,
             "rms_error_pct": None, "max_abs_error_n": None, "truth_rms_error_n": None}
        if steady.any():
            err = fh[steady] - fd[steady]
            rms = float(np.sqrt(np.mean(err * err)))
            t0, t1 = float(tf[steady][0]), float(tf[steady][-1])
            f.update(steady_start_s=t0, steady_end_s=t1, mean_n=_fin(np.mean(fh[steady])),
                     rms_error_n=_fin(rms), max_abs_error_n=_fin(np.max(np.abs(err))),
                     rms_error_pct=_fin(100.0 * rms / abs(fd_final)) if fd_final else None)
            if len(tt):
                win = (tt >= t0) & (tt <= t1)
                fh_true = np.sum(tr["n"][win] * tr["fe"][win], axis=1) if win.any() else None
                if fh_true is not None and np.isfinite(fh_true).any():
                    e2 = fh_true[np.isfinite(fh_true)] - fd_final
                    f["truth_rms_error_n"] = _fin(np.sqrt(np.mean(e2 * e2)))
        s["force"] = f

    # tangential
    s["tangential"] = None
    if is_force.any():
        radius = float(m.surface.radius_m) if m is not None else 1.0
        e = tangential_error_m(st["q_l"][is_force], st["q_d"][is_force], kind, radius)
        e = e[np.isfinite(e)]
        if len(e):
            s["tangential"] = {"rms_error_m": _fin(np.sqrt(np.mean(e * e))),
                               "max_error_m": _fin(np.max(e)), "samples": int(len(e))}

    # attitude, thrust
    att = {"max_tilt_deg": None, "max_tilt_t_s": None, "max_rate_rad_s": None,
           "max_rate_t_s": None}
    if len(tt):
        tilt = tilt_deg(tr["quat"])
        if np.isfinite(tilt).any():
            i = int(np.nanargmax(tilt))
            att.update(max_tilt_deg=_fin(tilt[i]), max_tilt_t_s=float(tt[i]))
        rate = np.linalg.norm(tr["omega"], axis=1)
        if np.isfinite(rate).any():
            i = int(np.nanargmax(rate))
            att.update(max_rate_rad_s=_fin(rate[i]), max_rate_t_s=float(tt[i]))
    s["attitude"] = att
    thr = st["thrust"][np.isfinite(st["thrust"])] if len(st["t"]) else []
    s["thrust"] = ({"min_n": _fin(np.min(thr)), "max_n": _fin(np.max(thr)),
                    "mean_n": _fin(np.mean(thr))} if len(thr) else None)

    s["link"] = _link_summary(d)

    # events, outcome, verdict
    s["events"] = _event_list(d.events)
    s["failsafes"] = [e for e in s["events"] if _is_failsafe(e["name"])]
    outs = [e for e in d.events if e["name"].lower() in OUTCOME_NAMES]
    if outs:
        text = outs[-1]["text"]
        words = text.strip().lower().split()
        first_word = words[0].strip(":,.;!") if words else ""
        s["outcome"], s["completed"] = text, first_word in COMPLETED_WORDS
        s["outcome_source"] = "event"
    else:
        last_phase = phases[-1]["phase"] if phases else None
        final = m.task.phases[-1] if m is not None and m.task.phases else "land"
        done = (last_phase in (final, "done") and s["log_complete"] and not s["failsafes"])
        word = "completed" if done else "unknown"
        s["outcome"] = f"{word} (no outcome event; last phase {last_phase or 'none'})"
        s["completed"], s["outcome_source"] = done, "last_phase"
    reasons = []
    if not s["completed"]:
        why = f"not completed: {s['outcome']}"
        if not s["log_complete"]:
            why += " (the log was cut short)"
        reasons.append(why)
    if s["failsafes"]:
        names = ", ".join(sorted({e["name"] for e in s["failsafes"]}))
        reasons.append(f"{len(s['failsafes'])} failsafe event(s): {names}")
    f = s["force"]
    if f is None:
        reasons.append("no force phase in /offboard/status")
    elif f["rms_error_pct"] is None:
        reasons.append("f_d never reached its final value with a valid f_h")
    elif f["rms_error_pct"] > FORCE_RMS_PCT_MAX:
        reasons.append(f"force RMS error {f['rms_error_pct']:.2f} % of f_d > "
                       f"{FORCE_RMS_PCT_MAX:g} %")
    tg = s["tangential"]
    if f is not None and tg is None:
        reasons.append("no valid q_l / q_d in the force phase")
    elif tg is not None and tg["rms_error_m"] > TANGENTIAL_RMS_M_MAX:
        reasons.append(f"tangential RMS error {tg['rms_error_m'] * 1e3:.2f} mm > "
                       f"{TANGENTIAL_RMS_M_MAX * 1e3:g} mm")
    s["verdict"] = "PASS" if not reasons else "FAIL"
    s["reasons"] = reasons
    s["thresholds"] = {"force_rms_pct": FORCE_RMS_PCT_MAX,
                       "tangential_rms_m": TANGENTIAL_RMS_M_MAX}
    return s


# ---------------------------------------------------------------------------------------------
# text


def _fmt(x, spec: str, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:{spec}}{unit}"


def _link_summary(d) -> dict | None:
    """What the plant's [link] faults did (None when the link was perfect): per direction
    (up = offboard -> plant) datagrams sent, lost (and %), duplicated, reordered; the latency
    the offboard compensated (median lead of its controller time over the sample time), ms."""
    c = d.counters.get("/plant/counters") or {}
    if "link_up_sent" not in c:
        return None
    out = {}
    for direction in ("up", "down"):
        g = {k: int(c.get(f"link_{direction}_{k}", 0) or 0)
             for k in ("sent", "lost", "duplicated", "reordered", "delivered")}
        g["lost_pct"] = 100.0 * g["lost"] / g["sent"] if g["sent"] else 0.0
        out[direction] = g
    leads = sorted(d.status_lead_us)
    out["compensated_ms"] = leads[len(leads) // 2] / 1e3 if leads else 0.0
    return out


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
        L.append(f"              mean f_h {_fmt(f['mean_n'], '.3f', ' N')}, RMS error "
                 f"{_fmt(f['rms_error_n'], '.4f', ' N')} ({_fmt(f['rms_error_pct'], '.2f', ' %')}"
                 f" of f_d), max |error| {_fmt(f['max_abs_error_n'], '.4f', ' N')}; true force "
                 f"RMS error {_fmt(f['truth_rms_error_n'], '.4f', ' N')}")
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
        L.append(f"  verdict     PASS (force RMS {f['rms_error_pct']:.2f} % <= "
                 f"{FORCE_RMS_PCT_MAX:g} %, tangential RMS {tg['rms_error_m'] * 1e3:.2f} mm <= "
                 f"{TANGENTIAL_RMS_M_MAX * 1e3:g} mm)")
    else:
        L.append(f"  verdict     FAIL: {'; '.join(s['reasons'])}")
    for p in s.get("plots", []):
        L.append(f"  plot        {p}")
    return "\n".join(L)


# ---------------------------------------------------------------------------------------------
# plots (matplotlib only here, Agg, no pyplot state)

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
            from mission.model import G_M_S2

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
