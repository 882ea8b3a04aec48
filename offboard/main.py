"""`aerotool offboard [MISSION] [--connect URL]`: the controller alone, against any PX4-like autopilot."""

from __future__ import annotations

import sys


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", help="mission TOML file (default: mission/wall.toml)")
    p.add_argument("--connect", default=None,
                   help="where to listen for the autopilot (default udpin:0.0.0.0:14540, "
                        "+N with --instance N)")
    p.add_argument("--instance", type=int, default=0, help="PX4 SITL instance offset for ports")
    p.add_argument("--log", default=None, help="write this process's MCAP log part here")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--signing-key", default=None,
                   help="32-byte MAVLink 2 signing key file (default: the mission's [link] key)")


def progress_printer(stream=sys.stderr):
    """A one-line progress display (simulated time, phase, normal force) on a terminal."""
    last = [-1.0]

    def show(status: dict) -> None:
        t = status.get("t_s", 0.0)
        if t - last[0] < 0.25:
            return
        last[0] = t
        stream.write(f"\r  t = {t:6.2f} s  phase {status.get('phase', '?'):<9} "
                     f"law {status.get('law', '?'):<8} f_h = {status.get('force_normal_n', 0.0):6.2f} N"
                     f" (f_d {status.get('force_desired_n', 0.0):5.2f})   ")
        stream.flush()
    return show


def run(args) -> int:
    from mission.model import default_mission_path, load_mission
    from offboard.client import main_loop
    from wirelog.signing import load_key

    mission = load_mission(args.mission or default_mission_path())
    connect = args.connect or f"udpin:0.0.0.0:{14540 + args.instance}"
    key = load_key(args.signing_key, mission)
    recorder = None
    if args.log:
        from wirelog.log import LogWriter
        recorder = LogWriter(args.log, metadata=None, attachments=None)
    progress = None
    if not args.quiet and sys.stderr.isatty():
        progress = progress_printer()
    try:
        return main_loop(mission, connect=connect, recorder=recorder, progress=progress,
                         signing_key=key)
    finally:
        if progress is not None:
            sys.stderr.write("\n")
        if recorder is not None:
            recorder.close()
