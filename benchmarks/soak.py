"""Soak benchmark: fly the default mission in REAL TIME for minutes at the control rate (the
ODOMETRY rate the offboard asks for: 100 Hz by default; the plant starts at PX4's 30 Hz until it
asks) with the plant and the offboard as two OS processes, and report how well the wall clock was kept.

    python benchmarks/soak.py [--minutes 10] [--json OUT] [--instance N] [--keep]

Why: lockstep runs (the default of `aerotool fly`, every CI test) cannot miss a deadline; a real
PX4 and MAVSDK / QGroundControl run on the wall clock. This measures, over a long flight, whether
the plant's real-time loop keeps its period (10 ms) and how regularly the offboard's setpoints come
back. It is a script for a quiet machine, not a CI-timed test (tests/system/test_soak.py runs 6 s of it).

What it does: writes a soak mission into a temporary folder (mission/wall.toml with the force
phase stretched to fill the duration: `[task] force_duration_s = duration - NON_FORCE_S`, and a
`[run] max_duration_s` guard); runs `aerotool plant MISSION --realtime --timing T` and
`aerotool offboard MISSION` on a free instance, each in its own session (like aerotool/fly.py);
when the offboard exits (the mission's outcome) it stops the plant with SIGTERM and reads the
plant's wall-clock stamps (sitl_plant.endpoint.Timing). A duration too short for the whole
mission (< NON_FORCE_S + MIN_FORCE_S) instead ends on the mission's time limit (outcome "aborted:
time limit", expected then).

Report (`analyze`, a pure function: the stamp arrays in, a dict out; all times wall clock):
  steps, wall duration       control steps of the plant, first to last step start
  missed deadlines           steps that began >= one control period after their deadline (the
                             loop's `next_wall`); also how many >= 1 ms late
  step lateness              start - deadline, p50 / p99 / max; the >= 1 ms late ones split into
                             catching up (the previous step ended after this deadline), loop
                             (>= 1 ms of the plant's CPU between the two steps: receive, replies)
                             and OS (neither: the process was woken or run late)
  step wall / CPU time       of `_step` itself; wall - CPU >= 1 ms: the plant was preempted
  loop CPU between steps     the plant's CPU from one step's end to the next one's start
  setpoint interval, jitter  between consecutive accepted SET_ATTITUDE_TARGETs, and |interval - T|
  round trip                 bundle with ODOMETRY t_us sent -> the setpoint with time_boot_ms ==
                             t_us // 1000 handled by the plant
  late setpoints             answers handled after the plant's next step had already begun (that
                             step flew the previous setpoint)
  unanswered bundles         ODOMETRY bundles between the first and the last answered one that
                             were never answered
  realtime overruns          re-anchors of the real-time loop (more than REALTIME_MAX_LAG_S behind;
                             the periods skipped are lost for good)
  outcome, CPU               the offboard's exit code and outcome line; CPU s of each process,
                             the plant loop's preemptions and page faults (getrusage), and the
                             machine's other CPU use and steal time meanwhile (/proc/stat): was
                             the machine quiet?

Nothing is asserted; `--json OUT` writes the numbers.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

NON_FORCE_S = 25.0
"""Simulated time of the default mission outside the force phase, with some slack (measured:
22.05 s from t = 0 to "completed" in lockstep, 22.3 s in real time, where the offboard joins
0.03-0.1 s after the plant's start): the soak flies ~97 % of its duration in the force phase."""
MIN_FORCE_S = 2.0          # a shorter force phase: end on the time limit instead
RUN_GUARD_S = 60.0         # [run] max_duration_s = duration + this (a stuck run still ends)
ABORT_TAIL_S = 2.0         # the offboard flies this long after the time limit (offboard.client)
START_MARGIN_S = 30.0      # wall: start-up (a fresh clone compiles the kernels, 9-13 s) + landing
STOP_WAIT_S = 10.0         # wall: the plant's exit after SIGTERM, then SIGKILL
OFFBOARD_STOP_S = 25.0     # wall: the offboard's clean stop after SIGTERM (it lands; <= 20 s)
INSTANCES = (1, 10)        # wire.px4.free_instance range (aerotool/fly.py MAX_INSTANCE)


class SoakError(Exception):
    """A problem reported as one line (exit 2)."""


# ---------------------------------------------------------------------------- mission
def _set_key(text: str, section: str, key: str, value: str) -> str:
    """`key = value` in `[section]` of TOML text: the key's line replaced (its comment too), or
    inserted after the section header, or a new section appended. Plain `[name]` headers only."""
    lines = text.splitlines(keepends=True)
    header = re.compile(r"^\s*\[\s*" + re.escape(section) + r"\s*\]\s*(#.*)?$")
    any_header = re.compile(r"^\s*\[")
    key_line = re.compile(r"^\s*" + re.escape(key) + r"\s*=")
    start = next((i for i, ln in enumerate(lines) if header.match(ln)), None)
    new = f"{key} = {value}\n"
    if start is None:
        tail = "" if text.endswith("\n") or not text else "\n"
        return text + tail + f"\n[{section}]\n" + new
    end = next((i for i in range(start + 1, len(lines)) if any_header.match(lines[i])),
               len(lines))
    hits = [i for i in range(start + 1, end) if key_line.match(lines[i])]
    if len(hits) > 1:
        raise SoakError(f"[{section}] {key} is given {len(hits)} times in the base mission")
    if hits:
        lines[hits[0]] = new
    else:
        lines.insert(start + 1, new)
    return "".join(lines)


def soak_mission_text(base_text: str, duration_s: float) -> tuple[str, str]:
    """The soak mission (TOML text) for `duration_s` of flight, and the outcome to expect
    ("completed", or "time limit" when the duration is too short for the whole mission).
    Validated with mission.model.parse_mission."""
    from aerotool.mission.model import MissionError, parse_mission

    text = _set_key(base_text, "mission", "name", '"wall-soak"')
    force_s = duration_s - NON_FORCE_S
    if force_s >= MIN_FORCE_S:
        text = _set_key(text, "task", "force_duration_s", repr(round(force_s, 3)))
        limit_s, expect = duration_s + RUN_GUARD_S, "completed"
    else:
        limit_s, expect = max(duration_s - ABORT_TAIL_S, 1.0), "time limit"
        # the plan is longer than the limit on purpose (mission.feasibility refuses it otherwise)
        text = _set_key(text, "run", "time_limit_ends_run", "true")
    text = _set_key(text, "run", "max_duration_s", repr(round(limit_s, 3)))
    try:
        m = parse_mission(text, "<soak mission>")
    except MissionError as e:
        raise SoakError(f"the soak mission is invalid: {e}") from None
    if not math.isclose(m.run.max_duration_s, limit_s) or (
            expect == "completed" and not math.isclose(m.task.force_duration_s, force_s,
                                                       abs_tol=1e-3)):
        raise SoakError("the soak mission does not read back as written")
    return text, expect


# ---------------------------------------------------------------------------- analysis
def _pcts(x, scale: float = 1.0) -> dict:
    """p50 / p99 / max of x * scale (numpy's linear percentiles); None each when x is empty."""
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(x, [50.0, 99.0])
    return {"p50": float(p50) * scale, "p99": float(p99) * scale, "max": float(x.max()) * scale}


def _i64(t, name: str) -> np.ndarray:
    return np.asarray(t.get(name, ()), dtype=np.int64).reshape(-1)


def analyze(t) -> dict:
    """The soak report from the plant's stamps (`t`: a mapping like the --timing .npz, see
    sitl_plant.endpoint.Timing; `period_us` and optionally `speed` scalars). Pure: arrays in,
    a dict of plain numbers out (times in ms unless named otherwise)."""
    period_us = int(np.asarray(t["period_us"]))
    speed = float(np.asarray(t.get("speed", 1.0)))
    period_ns = period_us * 1000.0 / speed          # wall ns per control period
    deadline, start = _i64(t, "step_deadline_ns"), _i64(t, "step_start_ns")
    if deadline.size != start.size:
        raise ValueError("step_deadline_ns and step_start_ns differ in length")
    sp_ns, sp_ms = _i64(t, "setpoint_arrival_ns"), _i64(t, "setpoint_time_boot_ms")
    b_ns, b_odo = _i64(t, "bundle_wall_ns"), _i64(t, "bundle_odometry_us")
    re_lag = _i64(t, "reanchor_lag_ns")
    r: dict = {"period_ms": period_ns * 1e-6, "steps": int(start.size)}

    # steps: lateness against the real-time deadline (lockstep steps have none: -1)
    timed = deadline >= 0
    late_ns = (start - deadline)[timed]
    r["wall_duration_s"] = float(start[-1] - start[0]) * 1e-9 if start.size > 1 else 0.0
    r["realtime_factor"] = ((start.size - 1) * period_us * 1e-6 / r["wall_duration_s"]
                            if r["wall_duration_s"] > 0 else None)
    r["missed_deadlines"] = int(np.count_nonzero(late_ns >= period_ns))
    r["missed_deadlines_1ms"] = int(np.count_nonzero(late_ns >= 1_000_000))
    r["step_lateness_ms"] = _pcts(late_ns, 1e-6)
    # why >= 1 ms late: still catching up (the previous step ended after this deadline), the
    # loop's own work between the steps (>= 1 ms of CPU), or else the OS (woken or run late)
    end, cpu, between = (_i64(t, "step_end_ns"), _i64(t, "step_cpu_ns"),
                         _i64(t, "between_cpu_ns"))
    if end.size == start.size and start.size:
        dur = end - start
        r["step_wall_ms"] = _pcts(dur, 1e-6)
        late_1ms = timed & (start - deadline >= 1_000_000)
        prev_end = np.concatenate(([np.iinfo(np.int64).min], end[:-1]))
        behind = late_1ms & (prev_end > deadline)
        work = late_1ms & ~behind & ((between >= 1_000_000) if between.size == start.size
                                     else False)
        r["late_catching_up"] = int(np.count_nonzero(behind))
        r["late_loop_work"] = int(np.count_nonzero(work))
        r["late_os"] = int(np.count_nonzero(late_1ms & ~behind & ~work))
        if cpu.size == start.size:
            r["step_cpu_ms"] = _pcts(cpu, 1e-6)
            r["steps_preempted_1ms"] = int(np.count_nonzero(dur - cpu >= 1_000_000))
        if between.size == start.size:
            r["between_steps_cpu_ms"] = _pcts(between[1:], 1e-6)

    # setpoints: inter-arrival interval and its jitter around the period
    r["setpoints"] = int(sp_ns.size)
    iv = np.diff(sp_ns).astype(np.float64)
    r["setpoint_interval_ms"] = _pcts(iv, 1e-6)
    r["setpoint_jitter_ms"] = _pcts(np.abs(iv - period_ns), 1e-6)

    # round trip: each ODOMETRY bundle (first send of each stamp) -> its first answer
    odo = b_odo >= 0
    o_us, first = np.unique(b_odo[odo], return_index=True)
    o_sent = b_ns[odo][first]
    order = np.argsort(o_sent, kind="stable")
    o_us, o_sent = o_us[order], o_sent[order]
    a_ms, a_first = np.unique(sp_ms, return_index=True)       # the first answer of each stamp
    a_ns = sp_ns[a_first]
    want = o_us // 1000
    answered = np.zeros(want.size, dtype=bool)
    arrive = np.zeros(want.size, dtype=np.int64)
    if a_ms.size:
        pos = np.minimum(np.searchsorted(a_ms, want), a_ms.size - 1)
        answered = a_ms[pos] == want
        arrive = np.where(answered, a_ns[pos], 0)
    answered &= arrive >= o_sent                              # an answer before its question: no
    idx = np.flatnonzero(answered)
    if idx.size:
        window = slice(idx[0], idx[-1] + 1)
        r["bundles_in_window"] = int(idx[-1] + 1 - idx[0])
        r["unanswered_bundles"] = int(np.count_nonzero(~answered[window]))
    else:
        r["bundles_in_window"] = 0
        r["unanswered_bundles"] = 0
    r["answered_bundles"] = int(idx.size)
    rtt = (arrive - o_sent)[answered]
    r["round_trip_ms"] = _pcts(rtt, 1e-6)
    # late: handled after the step that followed the bundle's send had begun
    nxt = np.searchsorted(start, o_sent[answered], side="right")
    has_next = nxt < start.size
    late = np.zeros(nxt.size, dtype=bool)
    late[has_next] = arrive[answered][has_next] > start[nxt[has_next]]
    r["late_setpoints"] = int(np.count_nonzero(late))
    r["setpoints_unmatched"] = int(sp_ns.size - np.isin(sp_ms, want[answered]).sum())

    # re-anchors of the real-time loop
    r["realtime_overruns"] = int(np.asarray(t.get("realtime_overruns", re_lag.size)))
    r["reanchor_lag_ms"] = _pcts(re_lag, 1e-6)
    r["periods_skipped"] = int(np.floor(re_lag / period_ns).sum()) if re_lag.size else 0
    return r


def _fmt3(d: dict) -> str:
    if d["max"] is None:
        return "n/a"
    return f"{d['p50']:8.3f} / {d['p99']:8.3f} / {d['max']:8.3f}"


def format_report(r: dict) -> str:
    """The report dict as a table (ms unless named otherwise)."""
    out = []
    w = 38

    def row(name, value):
        out.append(f"  {name:<{w}} {value}")

    row("duration (planned, wall)", f"{r['duration_s']:.1f} s" if "duration_s" in r else "n/a")
    row("control period", f"{r['period_ms']:.3f} ms")
    row("steps", f"{r['steps']}")
    rtf = r.get("realtime_factor")
    row("wall duration (first..last step)",
        f"{r['wall_duration_s']:.3f} s" + (f"  (sim/wall {rtf:.5f})" if rtf else ""))
    row("missed deadlines (>= 1 period late)", f"{r['missed_deadlines']}")
    row("steps >= 1 ms late", f"{r['missed_deadlines_1ms']}")
    row("step lateness p50 / p99 / max (ms)", _fmt3(r["step_lateness_ms"]))
    if "late_catching_up" in r:
        row(">= 1 ms late: catching up/loop/OS",
            f"{r['late_catching_up']} / {r['late_loop_work']} / {r['late_os']}")
    if "step_wall_ms" in r:
        row("step wall time p50 / p99 / max (ms)", _fmt3(r["step_wall_ms"]))
    if "step_cpu_ms" in r:
        row("step CPU time p50 / p99 / max (ms)", _fmt3(r["step_cpu_ms"]))
        row("steps preempted (wall - CPU >= 1 ms)", f"{r['steps_preempted_1ms']}")
    if "between_steps_cpu_ms" in r:
        row("loop CPU between steps p50/p99/max", _fmt3(r["between_steps_cpu_ms"]))
    row("setpoints accepted", f"{r['setpoints']}")
    row("setpoint interval p50 / p99 / max (ms)", _fmt3(r["setpoint_interval_ms"]))
    row("jitter |interval - T| p50/p99/max (ms)", _fmt3(r["setpoint_jitter_ms"]))
    row("round trip p50 / p99 / max (ms)", _fmt3(r["round_trip_ms"]))
    row("late setpoints (after the next step)", f"{r['late_setpoints']}")
    row("bundles never answered", f"{r['unanswered_bundles']} of {r['bundles_in_window']}")
    row("realtime overruns (re-anchors)",
        f"{r['realtime_overruns']}" + (f"  ({r['periods_skipped']} periods skipped, max lag "
                                        f"{r['reanchor_lag_ms']['max']:.1f} ms)"
                                        if r["realtime_overruns"] and r["reanchor_lag_ms"]["max"]
                                        is not None else ""))
    if "outcome" in r:
        row("mission outcome", f"{r['outcome']} (offboard exit {r['offboard_exit']}, "
                               f"expected {r['expected_outcome']})")
    if "plant_cpu_s" in r:
        row("CPU s plant / offboard",
            f"{r['plant_cpu_s']:.1f} / {r['offboard_cpu_s']:.1f}"
            + (f"  (plant loop {r['plant_loop_cpu_s']:.1f}, system "
               f"{r['plant_loop_system_cpu_s']:.2f})" if "plant_loop_cpu_s" in r else ""))
    if "plant_loop_involuntary_switches" in r:
        row("plant loop: preemptions / page faults",
            f"{r['plant_loop_involuntary_switches']} involuntary switches, "
            f"{r['plant_loop_major_faults']} major + {r['plant_loop_minor_faults']} minor faults")
    if "offboard_involuntary_switches" in r:
        row("offboard: involuntary switches", f"{r['offboard_involuntary_switches']}")
    if "machine_other_cpu_s" in r:
        row("machine: other CPU s / steal s",
            f"{r['machine_other_cpu_s']:.1f} / {r['machine_steal_s']:.2f}  "
            f"({r['cpus']} CPUs; a quiet machine: ~0)")
    return "\n".join(out)


# ---------------------------------------------------------------------------- the run
def _children_usage() -> tuple[float, int]:
    """(CPU s, involuntary context switches) of our reaped children so far."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime, ru.ru_nivcsw


def _machine_cpu() -> tuple[float, float] | None:
    """(busy CPU s, steal s) of the whole machine so far, from /proc/stat (None elsewhere)."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        hz = os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return None
    busy = v[0] + v[1] + v[2] + v[5] + v[6]     # user nice system irq softirq
    steal = v[7] if len(v) > 7 else 0
    return busy / hz, steal / hz


def _stop(proc: subprocess.Popen, grace_s: float) -> int:
    """SIGTERM `proc` (if it still runs), then SIGKILL after `grace_s`; its exit code."""
    if proc.poll() is not None:
        return proc.returncode
    proc.terminate()
    try:
        return proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


def run_soak(minutes: float, work: Path, instance: int | None = None) -> dict:
    """Fly the soak in `work` (a folder) on SITL `instance` (default: the first free one in
    INSTANCES); the report of `analyze` plus the run's facts."""
    from aerotool.mission.model import default_mission_path
    from aerotool.wire import px4

    duration_s = minutes * 60.0
    base = default_mission_path().read_text()
    text, expect = soak_mission_text(base, duration_s)
    mission_path = work / "soak.toml"
    mission_path.write_text(text)
    timing_path = work / "timing.npz"
    if instance is None:
        try:
            instance = px4.free_instance(*INSTANCES)
        except RuntimeError as e:
            raise SoakError(str(e)) from None
    elif not px4.ports_free(instance):
        raise SoakError(f"--instance {instance}: its UDP ports are in use")
    py = [sys.executable, "-m", "aerotool.cli"]
    plant_cmd = py + ["plant", str(mission_path), "--realtime", "--instance", str(instance),
                      "--timing", str(timing_path), "--quiet"]
    offboard_cmd = py + ["offboard", str(mission_path), "--instance", str(instance), "--quiet"]
    env = dict(os.environ)
    env.pop("AEROTOOL_PIN_CPU", None)          # real time: the two processes run in parallel
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in
                                                       env.get("PYTHONPATH", "").split(os.pathsep)
                                                       if p])
    plant_err, off_err = work / "plant.stderr", work / "offboard.stderr"
    cpu0, sw0 = _children_usage()
    mach0 = _machine_cpu()
    with open(plant_err, "wb") as pe, open(off_err, "wb") as oe:
        # own sessions, as aerotool fly: a Ctrl-C here reaches only us; we stop them in order
        plant = subprocess.Popen(plant_cmd, start_new_session=True, cwd=REPO, env=env,
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=pe)
        offboard = subprocess.Popen(offboard_cmd, start_new_session=True, cwd=REPO, env=env,
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=oe)
        t0 = time.monotonic()
        timed_out = False
        try:
            try:
                off_code = offboard.wait(timeout=duration_s * 1.05 + START_MARGIN_S)
            except subprocess.TimeoutExpired:
                timed_out = True
                off_code = _stop(offboard, OFFBOARD_STOP_S)     # it lands, then SIGKILL
            cpu1, sw1 = _children_usage()
            plant_early = plant.poll()
            plant_code = _stop(plant, STOP_WAIT_S)
            cpu2, sw2 = _children_usage()
            mach1 = _machine_cpu()
        except BaseException:
            for p in (offboard, plant):
                if p.poll() is None:
                    p.kill()
                    p.wait()
            raise
    wall_s = time.monotonic() - t0
    if not timing_path.exists():
        raise SoakError(f"the plant wrote no timing file (exit {plant_code}): "
                        f"{_last_line(plant_err) or 'no message'}")
    with np.load(timing_path) as z:
        stamps = {k: z[k] for k in z.files}
    r = analyze(stamps)
    line = _last_line(off_err)
    if off_code == 0:
        outcome = "completed"
    elif timed_out:
        outcome = f"no outcome within {wall_s:.0f} s (offboard stopped)"
    else:
        outcome = line.removeprefix("aerotool offboard: ") or f"exit {off_code}"
    r.update(duration_s=duration_s, instance=instance, outcome=outcome, offboard_exit=off_code,
             expected_outcome=expect, plant_exit=plant_code, plant_exited_early=plant_early
             is not None, run_wall_s=wall_s, offboard_cpu_s=cpu1 - cpu0, plant_cpu_s=cpu2 - cpu1,
             offboard_involuntary_switches=sw1 - sw0, cpus=os.cpu_count())
    for k in ("loop_cpu_s", "loop_system_cpu_s", "loop_minor_faults", "loop_major_faults",
              "loop_voluntary_switches", "loop_involuntary_switches"):
        if k in stamps:
            r["plant_" + k] = stamps[k].item()
    if mach0 is not None and mach1 is not None:
        # the machine's other work meanwhile (a quiet machine: ~0)
        r["machine_other_cpu_s"] = max(mach1[0] - mach0[0] - (cpu2 - cpu0), 0.0)
        r["machine_steal_s"] = mach1[1] - mach0[1]
    return r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0,
                    help="real-time flight duration, minutes (default 10)")
    ap.add_argument("--json", default=None, metavar="OUT", help="write the numbers here as JSON")
    ap.add_argument("--instance", type=int, default=None,
                    help="PX4 SITL instance offset of the ports (default: the first free of 1..9)")
    ap.add_argument("--keep", action="store_true",
                    help="keep the work folder (mission, timing .npz, stderr of both processes)")
    args = ap.parse_args(argv)
    try:
        if not (math.isfinite(args.minutes) and args.minutes > 0):
            raise SoakError(f"--minutes: expected a number > 0, got {args.minutes:g}")
        if args.json is not None:
            folder = os.path.dirname(os.path.abspath(args.json))
            if not os.path.isdir(folder) or os.path.isdir(args.json):
                raise SoakError(f"--json {args.json}: cannot write a file there")
        work = Path(tempfile.mkdtemp(prefix="aerotool-soak-"))
        try:
            print(f"soak: {args.minutes:g} min real time at the mission's telemetry rate, plant + offboard processes "
                  f"({work})", file=sys.stderr, flush=True)
            r = run_soak(args.minutes, work, args.instance)
        finally:
            if args.keep:
                print(f"soak: kept {work}", file=sys.stderr)
            else:
                shutil.rmtree(work, ignore_errors=True)
        print(format_report(r))
        if args.json is not None:
            try:
                with open(args.json, "w") as f:
                    json.dump(r, f, indent=1)
                    f.write("\n")
            except OSError as e:
                raise SoakError(f"--json {args.json}: cannot write it: {e.strerror}") from None
    except SoakError as e:
        print(f"soak: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
