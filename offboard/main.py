"""`aerotool offboard [MISSION] [--connect URL]`: the controller alone, against any PX4-like autopilot."""

from __future__ import annotations

import sys


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", help="mission TOML file (default: mission/wall.toml)")
    p.add_argument("--connect", default=None,
                   help="where to listen for the autopilot (default udpin:0.0.0.0:14540, "
                        "+N with --instance N)")
    p.add_argument("--sensor", default=None,
                   help="where to listen for the F/T sensor device (default: the --connect port "
                        "+ 1000, udpin:0.0.0.0:15540 for instance 0)")
    p.add_argument("--instance", type=int, default=0, help="PX4 SITL instance offset for ports")
    p.add_argument("--log", default=None, help="write this process's MCAP log part here")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--log-estimate", action="store_true",
                   help="also log the autopilot's estimate as flown (/offboard/estimate: "
                        "position, velocity, attitude, body rates of every sample)")
    p.add_argument("--sim-sync", action="store_true",
                   help="simulation: report each answered sample to the simulator on the F/T "
                        "sensor link, so a lockstep PX4 SITL's clock waits for the offboard "
                        "(aerotool fly --autopilot px4)")
    p.add_argument("--odometry-rates", choices=("instant", "mean"), default="instant",
                   help="what ODOMETRY's body rates are: the rate at the stamp (instant: "
                        "aerotool's replica) or, as real PX4 sends them, the mean over the "
                        "estimator's period ending at it (mean: aerotool fly --autopilot px4)")
    p.add_argument("--signing-key", default=None,
                   help="32-byte MAVLink 2 signing key file (default: the mission's [link] key)")


def progress_printer(stream=sys.stderr):
    """A one-line progress display (simulated time, phase, normal force) on a terminal."""
    last = [-1.0]

    def show(status: dict) -> None:
        t = status.get("t_s") or 0.0
        if t - last[0] < 0.25:
            return
        last[0] = t
        f_h, f_d = status.get("force_normal_n"), status.get("force_desired_n")
        f_h = f"{f_h:6.2f} N" if isinstance(f_h, float) and f_h == f_h else "     - "
        f_d = f"{f_d:5.2f}" if isinstance(f_d, float) and f_d == f_d else "  -  "
        stream.write(f"\r  t = {t:6.2f} s  phase {status.get('phase') or '?':<9} "
                     f"law {status.get('law') or 'free':<8} f_h = {f_h} (f_d {f_d})   ")
        stream.flush()
    return show


def run(args) -> int:
    from aerotool.mission.model import default_mission_path, load_mission
    from aerotool.offboard.client import main_loop, parse_connect
    from aerotool.offboard.errors import UsageError
    from aerotool.wire.signing import load_key

    from aerotool.wire import px4
    if args.connect is None and px4.instance_error(args.instance):
        raise UsageError(px4.instance_error(args.instance))
    mission = load_mission(args.mission or default_mission_path())
    _feasible(mission)                      # impossible: one line, exit 2, nothing flown
    connect = args.connect or f"udpin:0.0.0.0:{14540 + args.instance}"
    try:
        parse_connect(connect)           # a bad URL or port: one line, exit 2, before anything
    except ValueError as e:
        msg = str(e) if args.connect else f"--instance {args.instance}: {e}"
        raise UsageError(msg) from None
    sensor = getattr(args, "sensor", None)
    if sensor is not None:
        try:
            parse_connect(sensor)
        except ValueError as e:
            raise UsageError(str(e).replace("--connect", "--sensor")) from None
    elif parse_connect(connect)[1] + 1000 > 65535:
        raise UsageError(f"--connect {connect}: the sensor port (+1000) is past 65535; "
                         f"give --sensor")
    key = load_key(args.signing_key, mission)
    recorder = None
    if args.log:
        from aerotool.runlog.log import LogError, LogWriter
        try:
            recorder = LogWriter(args.log, metadata=None, attachments=None, source="offboard")
        except (OSError, LogError) as e:
            raise UsageError(f"--log: {e}") from None
    progress = None
    if not args.quiet and sys.stderr.isatty():
        progress = progress_printer()
    try:
        return main_loop(mission, connect=connect, recorder=recorder, progress=progress,
                         signing_key=key, sensor_connect=sensor,
                         log_estimate=getattr(args, "log_estimate", False),
                         sim_sync=getattr(args, "sim_sync", False),
                         odometry_rates=getattr(args, "odometry_rates", "instant"))
    finally:
        if progress is not None:
            sys.stderr.write("\n")
        if recorder is not None:
            recorder.close()


def _feasible(mission) -> None:
    """mission.feasibility: an impossible mission raises MissionError (exit 2); the risky
    findings are one warning line each on stderr (not under `aerotool fly`, which says them)."""
    import os

    from aerotool.mission.feasibility import require_feasible, warning_lines
    from aerotool.wire.lifeline import PARENT_ENV

    found = require_feasible(mission)
    if not os.environ.get(PARENT_ENV):
        for line in warning_lines(found, mission.path or "<mission>"):
            print(f"aerotool offboard: {line}", file=sys.stderr)
