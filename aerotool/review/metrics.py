"""Review's numbers: a run log read into arrays (`load_run` -> `RunData`) and reduced to the
summary dict (`summarize`). No printing, no matplotlib; numpy is imported on use. The
definitions (force phase, steady window, tangential error, ...) and the keys are in the doc of
aerotool.review; the topics read are docs/LOG.md's.
"""

from __future__ import annotations

import math

FORCE_RMS_PCT_MAX = 2.0
TANGENTIAL_RMS_M_MAX = 0.005
FAILSAFE_NAMES = ("offboard_loss", "abort", "escape", "collision", "hard_landing")
OUTCOME_NAMES = ("outcome", "mission_end")
COMPLETED_WORDS = ("completed", "complete", "success", "succeeded", "done", "ok", "pass",
                   "passed")
LEVEL_NAMES = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
TOPICS = ("/truth", "/offboard/status", "/events", "/plant/counters", "/offboard/counters")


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
    """Read a run log into arrays. Raises runlog.log.LogError for a missing / non-MCAP file."""
    import numpy as np

    from aerotool.runlog.log import read_log

    reader = read_log(path, topics=TOPICS)
    d = RunData()
    d.path = str(path)
    tr = {k: [] for k in ("t", "pos", "vel", "quat", "omega", "tip", "tipvel", "fe", "h", "n",
                          "contact", "collision", "sat", "fbody")}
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
            tr["fbody"].append(_vec(m.get("body_contact_force_ned_n"), 3))
            tr["h"].append(_num(m.get("h_m")))
            tr["n"].append(_vec(m.get("surface_normal_ned"), 3))
            tr["contact"].append(bool(m.get("in_contact")))
            tr["collision"].append(bool(m.get("collision")))
            sat = m.get("saturated_steps")
            tr["sat"].append([float(x) for x in sat] if isinstance(sat, list) and len(sat) == 4
                             else [math.nan] * 4)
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
        from aerotool.mission.model import MissionError, parse_mission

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
               "collision": np.asarray(tr["collision"], dtype=bool), "sat": arr(tr["sat"], 4),
               "fbody": arr(tr["fbody"], 3)}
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



def _event_list(events):
    return [dict(e) for e in events]


CRASH_NAMES = ("collision", "hard_landing")


def _crash_after(d, t0_s, outcome: str) -> str:
    """What an outcome line leaves out when the vehicle crashed after it (the abort's Hold or
    Land flown on): "; then <the first crash event> at t = X s (after the outcome: up to F N on
    the tip, F N on the body, tilt D deg)", from /events and /truth; "" when nothing crashed."""
    import numpy as np

    if t0_s is None:
        return ""
    crash = [e for e in d.events if e["name"] in CRASH_NAMES and e["t_s"] is not None
             and e["t_s"] > t0_s and e["text"] not in outcome]
    if not crash:
        return ""
    e = crash[0]
    out = f"; then {e['text']} at t = {e['t_s']:.3f} s"
    tr = d.truth
    t = tr["t"] if len(tr.get("t", ())) else np.zeros(0)
    after = t >= t0_s
    if after.any():
        parts = []
        for key, where in (("fe", "tip"), ("fbody", "body")):
            f = tr.get(key)
            if f is not None and len(f) == len(t):
                mag = np.linalg.norm(f[after], axis=1)
                if np.isfinite(mag).any():
                    parts.append(f"{float(np.nanmax(mag)):.0f} N on the {where}")
        tilt = tilt_deg(tr["quat"][after])
        if np.isfinite(tilt).any():
            parts.append(f"tilt {float(np.nanmax(tilt)):.0f} deg")
        if parts:
            out += " (after the outcome: up to " + ", ".join(parts) + ")"
    return out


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
             "rms_error_pct": None, "max_abs_error_n": None, "truth_rms_error_n": None,
             "truth_rms_error_pct": None,
             "sensor_noise_n": float(m.sensors.force_noise_n) if m is not None else None,
             "judged": None}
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
                    if fd_final:
                        f["truth_rms_error_pct"] = _fin(100.0 * f["truth_rms_error_n"]
                                                        / abs(fd_final))
            # the bar judges the controller (the true force) when /truth has it, else the sensor
            f["judged"] = "truth" if f["truth_rms_error_pct"] is not None else (
                "sensor" if f["rms_error_pct"] is not None else None)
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
    s["saturation"] = _saturation_summary(d, phases)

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
        if not s["completed"]:
            s["outcome"] += _crash_after(d, outs[-1]["t_s"], text)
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
    elif f["judged"] is None:
        reasons.append("f_d never reached its final value with a valid f_h")
    elif f["judged"] == "truth" and f["truth_rms_error_pct"] > FORCE_RMS_PCT_MAX:
        reasons.append(f"true force RMS error {f['truth_rms_error_pct']:.2f} % of f_d > "
                       f"{FORCE_RMS_PCT_MAX:g} %")
    elif f["judged"] == "sensor" and f["rms_error_pct"] > FORCE_RMS_PCT_MAX:
        reasons.append(f"force RMS error {f['rms_error_pct']:.2f} % of f_d > "
                       f"{FORCE_RMS_PCT_MAX:g} % (sensor; no true force in /truth)")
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


SATURATION_EVENTS = ("saturation", "torque_saturated", "thrust_saturated")
"""Events that say an actuator limit clipped a command (the plant's kernel: "saturation", the
first step of each axis; the offboard's decoding)."""
SATURATION_AXES = ("roll", "pitch", "yaw", "thrust")
"""/truth saturated_steps order."""


def _saturation_summary(d, phases=()) -> dict | None:
    """Actuator saturation, when the log says anything about it (None otherwise): the plant's
    counters whose name contains "saturat" (non-zero ones), the events SATURATION_EVENTS (count
    per name, the first time), and from /truth's cumulative saturated_steps the share of the
    force phase's physics steps each axis spent at its limit (force_phase_pct)."""
    c = d.counters.get("/plant/counters") or {}
    counters = {k: v for k, v in sorted(c.items())
                if "saturat" in k and isinstance(v, (int, float)) and not isinstance(v, bool)
                and v}
    ev = [e for e in d.events if e["name"] in SATURATION_EVENTS]
    share = _force_phase_saturation(d, phases)
    if not counters and not ev and not (share and any(share.values())):
        return None
    names: dict[str, int] = {}
    for e in ev:
        names[e["name"]] = names.get(e["name"], 0) + 1
    return {"counters": counters, "events": names,
            "first_event_s": ev[0]["t_s"] if ev else None,
            "first_text": ev[0]["text"] if ev else None, "force_phase_pct": share}


def _force_phase_saturation(d, phases) -> dict | None:
    """{axis: % of the force phases' physics steps at the limit} from /truth, or None."""
    import numpy as np

    tr = d.truth
    t, sat = tr.get("t"), tr.get("sat")
    if t is None or sat is None or not len(t) or not np.isfinite(sat).all():
        return None
    m = d.mission
    rate = float(m.plant.physics_rate_hz) if m is not None else 1000.0
    steps = np.zeros(4)
    total = 0.0
    for p in phases:
        if p["phase"] != "force":
            continue
        i0 = int(np.searchsorted(t, p["start_s"], side="left"))
        i1 = int(np.searchsorted(t, p["end_s"], side="right")) - 1
        if i1 <= i0:
            continue
        steps += sat[i1] - sat[i0]
        total += (t[i1] - t[i0]) * rate
    if total <= 0.0:
        return None
    return {a: round(float(100.0 * steps[k] / total), 2) for k, a in enumerate(SATURATION_AXES)}
