"""`aerotool plant [MISSION]`: the SITL plant alone, looking like PX4 SITL on the wire; with
`--autopilot px4` the simulator of a real PX4 SITL instead (sitl_plant.simulator: PX4 connects
to TCP 4560 + N, lockstep unless --realtime, exit 1 with one line when PX4 falls silent).

Real time by default (MAVSDK and QGroundControl know nothing of lockstep); `--lockstep` waits for
each setpoint. Ports of PX4 SITL instance N (`--instance N`): API link 14580+N -> 14540+N, GCS
link 18570+N -> 14550+N, the F/T sensor device 15580+N -> 15540+N (docs/px4.md). Runs until Ctrl-C, SIGTERM or SIGHUP, then exits 0; or until its
watchdog (sitl_plant.watchdog: the mission's run limit + 10 s of simulated time, or a diverged
physics) stops it: one line, exit 1. `--timing PATH` writes
wall-clock stamps of the loop (steps, setpoints, bundles) at exit, for benchmarks/soak.py.
"""

from __future__ import annotations

import sys


AUTOPILOTS = ("replica", "px4")
"""--autopilot: replica = the plant's own PX4 replica on PX4's MAVLink ports (the default);
px4 = the plant is the simulator of a real PX4 SITL (sitl_plant.simulator)."""


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?",
                   help="mission TOML file (default: mission/field.toml, PX4 SITL's open field, "
                        "running until stopped)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, default="replica",
                   help="replica: the plant plays PX4 itself (MAVLink UDP 14580/14540 + N, the "
                        "default); px4: the plant is the simulator of a real PX4 SITL (PX4 "
                        "connects to TCP 4560 + N; lockstep by default; docs/px4.md)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", action="store_true",
                   help="lockstep: step once per matching setpoint (the default of aerotool fly)")
    g.add_argument("--realtime", action="store_true",
                   help="real time on the wall clock (the default here)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="real-time factor: simulated seconds per wall second (default 1)")
    p.add_argument("--instance", type=int, default=0,
                   help="PX4 SITL instance N: every port + N (default 0)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the sensor noise (default: the mission's [sensors] seed)")
    p.add_argument("--bind", default="127.0.0.1", metavar="HOST",
                   help="address to bind the plant's ports on (default loopback)")
    p.add_argument("--log", default=None, metavar="MCAP",
                   help="write this process's MCAP log part here (/truth, MAVLink both ways, "
                        "/events)")
    p.add_argument("--log-motors", action="store_true",
                   help="also log /plant/motors every step (armed, the four motor commands in "
                        "[0, 1], the lagged thrust N and torque FRD N m), as --autopilot px4 "
                        "always does (benchmarks/px4_steps.py; off by default)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="32-byte MAVLink 2 signing key (default: the mission's [link] key)")
    p.add_argument("--quiet", action="store_true",
                   help="no start/stop lines (they are shown only on a terminal anyway)")
    p.add_argument("--timing", default=None, metavar="PATH",
                   help="record wall-clock stamps of every step, setpoint and bundle and write "
                        "them as a numpy .npz here at exit (benchmarks/soak.py; off by default)")


def run(args) -> int:
    import math
    import signal

    from aerotool.sitl_plant.errors import UsageError
    from aerotool.mission.model import field_mission_path, load_mission
    from aerotool.wire import px4
    from aerotool.wire.signing import load_key

    if not (math.isfinite(args.speed) and args.speed > 0.0):
        raise UsageError(f"--speed: expected a number > 0, got {args.speed:g}")
    if px4.instance_error(args.instance):
        raise UsageError(px4.instance_error(args.instance))
    from aerotool.mission.model import seed_error
    if args.seed is not None and seed_error(args.seed):
        raise UsageError(seed_error(args.seed))
    if args.timing is not None:
        import os

        folder = os.path.dirname(os.path.abspath(args.timing))
        if os.path.isdir(args.timing) or not os.path.isdir(folder) \
                or not os.access(folder, os.W_OK):
            raise UsageError(f"--timing {args.timing}: cannot write a file there")
    # no mission: PX4 SITL's world (the open field) and, as PX4 SITL, no run limit
    mission = load_mission(args.mission or field_mission_path())
    _feasible(mission, "plant")             # impossible: one line, exit 2, nothing flown
    if getattr(args, "autopilot", "replica") == "px4":
        if args.timing is not None:
            raise UsageError("--timing: the replica's loop stamps; not with --autopilot px4")
        if args.lockstep and args.realtime:      # (argparse's group forbids it already)
            raise UsageError("--lockstep / --realtime: one of them")
        return _run_simulator(args, mission)
    key = load_key(args.signing_key, mission)

    from .endpoint import BindError, PlantServer

    recorder = None
    if args.log:
        from pathlib import Path

        from aerotool.runlog.log import LogError, LogWriter, git_commit, run_metadata

        seed = mission.sensors.seed if args.seed is None else args.seed
        try:
            recorder = LogWriter(
                args.log, source="plant",
                metadata=run_metadata(mission.meta.name, seed,
                                      "lockstep" if args.lockstep else "realtime",
                                      commit=git_commit(Path(__file__).resolve().parents[1])),
                attachments={"mission.toml": mission.text})
        except LogError as e:
            raise UsageError(f"--log {e}") from None
        except OSError as e:
            raise UsageError(f"--log {args.log}: cannot write it: {e.strerror or e}") from None
    try:
        server = PlantServer(mission, instance=args.instance, lockstep=args.lockstep,
                             speed=args.speed, seed=args.seed, host=args.bind, signing_key=key,
                             recorder=recorder, timing=args.timing is not None,
                             run_limit=args.mission is not None,
                             log_motors=getattr(args, "log_motors", False))
    except BindError as e:            # the mission is fine; another instance holds the ports
        if recorder is not None:
            recorder.close()
        print(f"aerotool plant: {e}", file=sys.stderr)
        return px4.EXIT_PORTS_BUSY
    except OSError as e:  # e.g. an address that cannot be bound
        if recorder is not None:
            recorder.close()
        raise UsageError(f"--bind {args.bind}: {e.strerror or e}") from None

    def on_signal(signum, frame):
        server.stop()

    # SIGHUP too (a closed terminal, or `aerotool fly` gone: wire.lifeline): stop, close the log
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    from aerotool.wire.lifeline import watch_parent

    watch_parent(server.stop)
    n = args.instance
    chatty = not args.quiet and sys.stderr.isatty()
    if chatty:
        mode = "lockstep" if args.lockstep else f"real time x{args.speed:g}"
        print(f"aerotool plant: {mission.meta.name} ({mission.path}), {mode}; "
              f"API {args.bind}:{px4.PLANT_API_PORT + n} -> 127.0.0.1:{px4.CLIENT_API_PORT + n}, "
              f"GCS {args.bind}:{px4.PLANT_GCS_PORT + n} -> 127.0.0.1:{px4.GCS_PORT + n}, "
              f"F/T sensor {args.bind}:{px4.FT_SENSOR_PORT + n} -> "
              f"127.0.0.1:{px4.FT_CLIENT_PORT + n}; "
              f"Ctrl-C to stop", file=sys.stderr, flush=True)
    from aerotool.wire.perf import pin_from_env, settle_heap

    pin_from_env()
    settle_heap()
    try:
        server.run()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        server.close()
        server.stats.mark("stopped")
        if recorder is not None:
            # what was received, dropped and rejected over the whole run (docs/LOG.md "counters")
            recorder.record("/plant/counters", server.core.t_us * 1000, dict(server.all_counters))
            recorder.close()
        server.stats.mark("closed")
        server.stats.write(counters=server.all_counters, accelerated=server.core.accelerated)
        if server.timing is not None:
            c = server.all_counters
            try:
                server.timing.write(args.timing, period_us=server.period_us, speed=server.speed,
                                    lockstep=server.lockstep, steps=c["steps"],
                                    realtime_overruns=c["realtime_overruns"],
                                    setpoints_accepted=c["setpoints_accepted"])
            except OSError as e:
                raise UsageError(f"--timing {args.timing}: cannot write it: "
                                 f"{e.strerror or e}") from None
    if chatty:
        c = server.all_counters
        print(f"aerotool plant: stopped at t = {server.core.t_us / 1e6:.3f} s; "
              f"{c['steps']} steps, packets in {c['packets_in']} / out {c['packets_out']}, "
              f"garbage {c['garbage']}, setpoints rejected {c['setpoints_rejected']}",
              file=sys.stderr, flush=True)
    if server.watchdog is not None:
        # the watchdog stopped the run (sitl_plant.watchdog): one line, exit 1 (under
        # `aerotool fly` fly says it, from the log's watchdog event)
        import os

        if os.environ.get("AEROTOOL_OUTCOME_REPORTER") != "fly":
            print(f"aerotool plant: stopped by its watchdog: {server.watchdog}", file=sys.stderr,
                  flush=True)
        return 1
    return 0


def _open_log(args, mission, mode: str):
    """The process's LogWriter for --log (None without); a file that cannot be written is a
    UsageError (exit 2)."""
    if not args.log:
        return None
    from pathlib import Path

    from aerotool.sitl_plant.errors import UsageError
    from aerotool.runlog.log import LogError, LogWriter, git_commit, run_metadata

    seed = mission.sensors.seed if args.seed is None else args.seed
    try:
        return LogWriter(args.log, source="plant",
                         metadata=run_metadata(mission.meta.name, seed, mode,
                                               commit=git_commit(Path(__file__).resolve()
                                                                 .parents[1])),
                         attachments={"mission.toml": mission.text})
    except LogError as e:
        raise UsageError(f"--log {e}") from None
    except OSError as e:
        raise UsageError(f"--log {args.log}: cannot write it: {e.strerror or e}") from None


def _run_simulator(args, mission) -> int:
    """`aerotool plant --autopilot px4`: serve one PX4 SITL instance (sitl_plant.simulator).
    Lockstep unless --realtime; exit 0 on a signal, 1 when PX4 falls silent or the watchdog
    stops the run (one line each), 75 when the ports are taken."""
    import os
    import signal

    from aerotool.sitl_plant.errors import UsageError
    from aerotool.wire import px4

    from .simulator import PX4Silent, SimulatorServer
    from .simulator.server import BindError

    if args.signing_key:
        raise UsageError("--signing-key: the simulator link to PX4 is not signed (PX4's "
                         "simulator_mavlink never signs); drop it with --autopilot px4")
    lockstep = not args.realtime
    recorder = _open_log(args, mission, "lockstep" if lockstep else "realtime")
    holder: list = []                 # the server, once built; a signal before that is kept

    def on_signal(signum, frame):
        if holder and holder[0] is not None:
            holder[0].stop()
        else:
            holder.append(None)

    # the handlers first: a signal that comes while the ports are being bound still stops cleanly
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        server = SimulatorServer(mission, instance=args.instance, lockstep=lockstep,
                                 speed=args.speed, seed=args.seed, recorder=recorder,
                                 host=args.bind)
    except (BindError, OSError) as e:
        for s, h in old.items():
            signal.signal(s, h)
        if recorder is not None:
            recorder.close()
        if isinstance(e, BindError):
            print(f"aerotool plant: {e}", file=sys.stderr)
            return px4.EXIT_PORTS_BUSY
        raise UsageError(f"--bind {args.bind}: {e.strerror or e}") from None
    early = bool(holder)
    holder[:] = [server]
    if early:
        server.stop()
    from aerotool.wire.lifeline import watch_parent

    watch_parent(server.stop)
    n = args.instance
    chatty = not args.quiet and sys.stderr.isatty()
    if chatty:
        mode = "lockstep" if lockstep else f"real time x{args.speed:g}"
        ft = (f"F/T sensor {args.bind}:{px4.FT_SENSOR_PORT + n} -> "
              f"127.0.0.1:{px4.FT_CLIENT_PORT + n}" if mission.sensors.force_sensor
              else "no F/T sensor")
        print(f"aerotool plant: {mission.meta.name} ({mission.path}), PX4's simulator, {mode}; "
              f"waiting for PX4 SITL instance {n} on TCP {args.bind}:{server.port}; {ft}; "
              f"Ctrl-C to stop", file=sys.stderr, flush=True)
    silent = None
    try:
        server.run()
    except PX4Silent as e:
        silent = str(e)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        server.close()
        if recorder is not None:
            recorder.record("/plant/counters", server.t_us * 1000, dict(server.counters))
            recorder.close()
    if chatty:
        c = server.counters
        print(f"aerotool plant: stopped at t = {server.t_us / 1e6:.3f} s; {c['steps']} IMU "
              f"periods ({c['lockstep_steps']} lockstep), packets in {c['packets_in']} / out "
              f"{c['packets_out']}, garbage {c['garbage']}", file=sys.stderr, flush=True)
    if silent is not None:
        print(f"aerotool plant: {silent}", file=sys.stderr, flush=True)
        return 1
    if server.watchdog is not None:
        if os.environ.get("AEROTOOL_OUTCOME_REPORTER") != "fly":
            print(f"aerotool plant: stopped by its watchdog: {server.watchdog}", file=sys.stderr,
                  flush=True)
        return 1
    return 0


def _feasible(mission, who: str) -> None:
    """mission.feasibility: an impossible mission raises MissionError (exit 2); the risky
    findings are one warning line each on stderr (not under `aerotool fly`, which says them)."""
    import os
    import sys

    from aerotool.mission.feasibility import require_feasible, warning_lines
    from aerotool.wire.lifeline import PARENT_ENV

    found = require_feasible(mission, scope="plant")
    if not os.environ.get(PARENT_ENV):
        for line in warning_lines(found, mission.path or "<mission>"):
            print(f"aerotool {who}: {line}", file=sys.stderr)
