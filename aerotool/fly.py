"""`aerotool fly [MISSION]`: the SITL plant and the offboard controller as two OS processes on
loopback, lockstep by default, one MCAP per run, then the review summary.

Exit codes (0 / 1 / 2 / 130 / 143 / 129; a child's 75 relaunches on the next instance): README;
the watchdog, signals and orphans (wire.lifeline): docs/DEVNOTES.md "Hard edges" and
"Parallel runs and taken ports".
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from aerotool.wire import px4

MAX_INSTANCE = 10
WATCHDOG_STARTUP_S = 60.0
"""fly's wall-clock watchdog (`watchdog_s`): the children's start-up (a fresh checkout compiles
the numba kernels, 10-30 s on a loaded machine), s."""
WATCHDOG_SLACK_S = 15.0
"""... and the stop at the end (landing after Ctrl-C, the abort tail, closing the logs), s."""
FAILSAFE_TAIL_S = 5.0
"""When the offboard dies without an outcome, the plant flies on alone for its lockstep timeout +
COM_OF_LOSS_T + this (wall s; real time by then): the failsafe (retreat, Hold) is in the log."""
"""Instances 1..9: instance N's API port 14540+N must never be another instance's GCS port 14550+M,
or one run's offboard would hear another run's telemetry."""


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", help="mission TOML file (default: mission/wall.toml)")
    p.add_argument("--log", default=None,
                   help="MCAP file to write (default: logs/<mission>-<UTC time>.mcap)")
    p.add_argument("--realtime", action="store_true",
                   help="run the plant on the wall clock instead of lockstep")
    p.add_argument("--speed", type=float, default=1.0, help="real-time speed factor (--realtime)")
    p.add_argument("--seed", type=int, default=None, help="sensor noise seed (default: mission's)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--instance", type=int, default=None,
                   help="PX4 SITL instance offset for the ports (default: the first free one)")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wall-clock limit of the whole run, s: then both processes are stopped, "
                        "one line, exit 1 (default: from the mission's run limit, "
                        "aerotool.fly.watchdog_s)")
    p.add_argument("--autopilot", choices=("replica", "px4"), default="replica",
                   help="replica: the plant's own PX4 replica (the default); px4: your PX4 SITL "
                        "build (--px4) as a third process, the plant as its simulator")
    p.add_argument("--px4", default=None, metavar="DIR",
                   help="your PX4 SITL build folder (px4_sitl_default: bin/px4 and etc/) for "
                        "--autopilot px4 (default: the environment variable AEROTOOL_PX4)")
    p.add_argument("--px4-timeout", type=float, default=None, metavar="S",
                   help="--autopilot px4: wall-clock limit for PX4 to start and its estimator "
                        "to be ready (home set), s (default 60)")


MAX_RELAUNCHES = 5
"""Relaunches on another instance when a child finds its ports taken (EXIT_PORTS_BUSY)."""


def pick_instance(start: int | None = None) -> int:
    """A free instance offset for the four UDP ports (instance 0 is left to PX4/MAVSDK).

    The search starts at a place given by our process id, so that runs started at the same moment
    (a sweep, parallel tests) do not race for the same ports between this check and the bind."""
    if start is None:
        start = 1 + os.getpid() % (MAX_INSTANCE - 1)
    for k in range(MAX_INSTANCE - 1):
        n = 1 + (start - 1 + k) % (MAX_INSTANCE - 1)
        if px4.ports_free(n):
            return n
    raise RuntimeError("no free instance offset for the UDP ports")


def default_log_path(mission_name: str, logs_dir: Path = Path("logs")) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    path = logs_dir / f"{mission_name}-{stamp}.mcap"
    k = 1
    while path.exists():
        path = logs_dir / f"{mission_name}-{stamp}-{k}.mcap"
        k += 1
    return path


def _child_env(lockstep: bool) -> dict:
    """The children's environment. The offboard does not print its outcome line (fly prints the
    run's, from the log: one line per run, not one per process). In lockstep both pin themselves to one CPU (docs/PERFORMANCE.md
    rule 4: lockstep has no parallelism; a cross-CPU wake-up costs ~80 us) once their start-up
    is done (wire.perf.pin_from_env), so that the two start-ups still use every CPU."""
    env = dict(os.environ)
    env["AEROTOOL_OUTCOME_REPORTER"] = "fly"     # the offboard leaves the outcome line to us
    if lockstep:
        try:
            env["AEROTOOL_PIN_CPU"] = str(min(os.sched_getaffinity(0)))
        except (AttributeError, OSError):
            pass
    return env


def watchdog_s(mission, speed: float = 1.0) -> float:
    """fly's wall-clock limit for a run of `mission`, s (`--timeout` overrides it).

    The slowest a healthy run can go is the plant on its own clock: real time x `speed` (lockstep
    falls back to real time after lockstep_timeout_s without a setpoint), up to its own simulated
    run limit (sitl_plant.watchdog: [run] max_duration_s + its tail). Add the children's start-up
    (WATCHDOG_STARTUP_S), that timeout, the offboard-loss failsafe tail, and WATCHDOG_SLACK_S."""
    from aerotool.sitl_plant.watchdog import run_limit_us

    p = mission.plant
    return (WATCHDOG_STARTUP_S + run_limit_us(mission) * 1e-6 / speed + p.lockstep_timeout_s
            + p.offboard_loss_timeout_s + FAILSAFE_TAIL_S + WATCHDOG_SLACK_S)


def log_target(log_arg: str | None, mission_name: str) -> tuple[Path, Path]:
    """(the MCAP to write, the folder of its parts), checked before anything flies: `--log` onto
    a directory, into a missing or non-folder parent, or where nothing can be written is a
    UsageError (one line, exit 2). Without `--log`: logs/<mission>-<UTC time>.mcap, logs/ made."""
    from aerotool.errors import UsageError

    if log_arg is None:
        out = default_log_path(mission_name)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UsageError(f"cannot create the log folder {out.parent}: "
                             f"{e.strerror or e}") from None
    else:
        out = Path(log_arg)
        if out.is_dir():
            raise UsageError(f"--log {log_arg}: is a directory; expected the MCAP file to write "
                             f"(e.g. {out / 'run.mcap'})")
        if not out.parent.exists():
            raise UsageError(f"--log {log_arg}: its folder {out.parent} does not exist")
        if not out.parent.is_dir():
            raise UsageError(f"--log {log_arg}: {out.parent} is not a folder")
        if out.exists() and not os.access(out, os.W_OK):
            raise UsageError(f"--log {log_arg}: the file exists and cannot be written")
    parts_dir = out.parent / f".{out.stem}.parts"
    made = not parts_dir.exists()
    try:                      # can we write there at all? (a read-only place, no permission)
        parts_dir.mkdir(exist_ok=True)
        probe = parts_dir / ".probe"
        probe.touch()
        probe.unlink()
    except OSError as e:
        if made:
            try:
                parts_dir.rmdir()
            except OSError:
                pass
        what = "--log " + log_arg if log_arg is not None else f"log {out}"
        raise UsageError(f"{what}: cannot write in {out.parent}: {e.strerror or e}") from None
    return out, parts_dir


class _Signals:
    """SIGINT, SIGTERM and SIGHUP while fly runs: the first raises KeyboardInterrupt in the main
    loop (stop the children in order, write the log), `signum` remembers which (exit 128 +
    signum). `hold()`: from then on they are only noted, so the log is merged whatever comes."""

    NAMES = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self):
        self.signum: int | None = None
        self._raise = True
        self._old = {s: signal.signal(s, self._on) for s in self.NAMES}

    def _on(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        if self._raise:
            raise KeyboardInterrupt

    def hold(self) -> None:
        self._raise = False

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def _say(text: str) -> None:
    """A line on stderr; a terminal that hung up (SIGHUP) must not stop the log being written."""
    try:
        print(text, file=sys.stderr, flush=True)
    except OSError:
        pass


def run(args) -> int:
    from aerotool.errors import UsageError
    from aerotool.mission.model import default_mission_path, load_mission
    from aerotool.wire.lifeline import PARENT_ENV, preexec_die_with_parent

    mission_path = Path(args.mission) if args.mission else default_mission_path()
    mission = load_mission(mission_path)           # a bad file: one line, exit 2 (cli.py)
    from aerotool.mission.feasibility import require_feasible, warning_lines
    for line in warning_lines(require_feasible(mission), str(mission_path)):   # impossible: exit 2
        _say(f"aerotool fly: {line}")
    if not (args.speed > 0 and args.speed < float("inf")):
        raise UsageError(f"--speed: expected a factor > 0, got {args.speed:g}")
    from aerotool.mission.model import seed_error
    if args.seed is not None and seed_error(args.seed):
        raise UsageError(seed_error(args.seed))
    if args.instance is not None and px4.instance_error(args.instance):
        raise UsageError(px4.instance_error(args.instance))
    if args.timeout is not None and not (args.timeout > 0 and args.timeout < float("inf")):
        raise UsageError(f"--timeout: expected seconds > 0, got {args.timeout:g}")
    px4_build = None
    if getattr(args, "autopilot", "replica") == "px4":
        from aerotool import px4sitl
        try:
            px4_build = px4sitl.find_build(args.px4)
        except px4sitl.PX4Error as e:
            raise UsageError(str(e)) from None
        if args.px4_timeout is not None and not (0 < args.px4_timeout < float("inf")):
            raise UsageError(f"--px4-timeout: expected seconds > 0, got {args.px4_timeout:g}")
        why = px4sitl.mocap_rate_error(mission)
        if why:
            raise UsageError(f"{mission_path}: {why}")
        return _run_px4(args, mission, mission_path, px4_build)
    if getattr(args, "px4", None) or getattr(args, "px4_timeout", None) is not None:
        raise UsageError("--px4 / --px4-timeout: only with --autopilot px4")
    seed = mission.sensors.seed if args.seed is None else args.seed
    out, parts_dir = log_target(args.log, mission.meta.name)     # before anything flies
    try:
        instance = args.instance if args.instance is not None else pick_instance()
    except RuntimeError as e:
        raise UsageError(str(e)) from None
    plant_part, offboard_part = parts_dir / "plant.mcap", parts_dir / "offboard.mcap"
    interactive = sys.stderr.isatty() and not args.quiet
    limit_s = (args.timeout if args.timeout is not None
               else watchdog_s(mission, args.speed if args.realtime else 1.0))

    py = [sys.executable, "-m", "aerotool.cli"]
    mode = ["--realtime", "--speed", repr(args.speed)] if args.realtime else ["--lockstep"]

    def commands(n: int):
        return (py + ["plant", str(mission_path), *mode, "--instance", str(n), "--seed",
                      str(seed), "--log", str(plant_part), "--quiet"],
                py + ["offboard", str(mission_path), "--instance", str(n), "--log",
                      str(offboard_part)] + ([] if interactive else ["--quiet"]))
    if interactive:
        print(f"aerotool fly: {mission.meta.name} ({mission_path}), "
              f"{'real time x' + format(args.speed, 'g') if args.realtime else 'lockstep'}, "
              f"seed {seed}, instance {instance}", file=sys.stderr)

    # Own sessions: the terminal's Ctrl-C reaches only us, and we stop the children in order.
    # And they die with us, even on SIGKILL (wire.lifeline: PR_SET_PDEATHSIG + a getppid watch).
    from aerotool.wire.perf import Stats
    stats = Stats("fly")
    env = _child_env(not args.realtime)
    env[PARENT_ENV] = str(os.getpid())
    preexec = preexec_die_with_parent(os.getpid())
    signals = _Signals()
    plant = offboard = None
    interrupted = timed_out = False
    code = None
    try:
        stats.mark("launch")
        deadline = time.monotonic() + limit_s
        def launch(n: int):
            plant_cmd, offboard_cmd = commands(n)
            pl = subprocess.Popen(plant_cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                                  env=env, preexec_fn=preexec)
            ob = subprocess.Popen(offboard_cmd, start_new_session=True,
                                  stdout=subprocess.DEVNULL, env=env, preexec_fn=preexec)
            return pl, ob

        plant, offboard = launch(instance)
        relaunches = 0
        try:
            while True:
                code, _, timed_out = _watch(offboard, deadline, plant)
                if px4.EXIT_PORTS_BUSY in (code, plant.poll()) and args.instance is None \
                        and relaunches < MAX_RELAUNCHES:
                    # another run took this instance's ports between our check and the bind
                    # (parallel runs): stop both, start over on the next free instance
                    for child in (offboard, plant):
                        if child.poll() is None:
                            child.kill()
                        child.wait()
                    for part in (plant_part, offboard_part):
                        part.unlink(missing_ok=True)
                    relaunches += 1
                    try:
                        instance = pick_instance(instance + 1)
                    except RuntimeError as e:
                        raise UsageError(str(e)) from None
                    plant, offboard = launch(instance)
                    continue
                if code is None and not timed_out:          # the plant's ports were taken
                    code = _wait(offboard, 10.0)
                break
        except KeyboardInterrupt:
            interrupted = True
            code = _interrupt(offboard, signals, "the plant")
        if not (interrupted or timed_out) and code not in (0, 1) and plant.poll() is None:
            # the offboard died without an outcome (killed, crashed): the plant goes on alone,
            # as a real vehicle would, and its offboard-loss failsafe flies into the log
            p = mission.plant
            grace_s = p.lockstep_timeout_s + p.offboard_loss_timeout_s + FAILSAFE_TAIL_S
            try:
                plant.wait(timeout=max(0.0, min(grace_s, deadline - time.monotonic())))
            except subprocess.TimeoutExpired:
                pass
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signals.hold()                  # from here on: stop the children, write the log
        stats.mark("offboard_done")
        if offboard is not None and offboard.poll() is None:
            offboard.send_signal(signal.SIGHUP)      # the watchdog, or a signal in between:
            _wait(offboard, 5.0)                     # stop at once
        if plant is not None:
            _stop(plant)
        stats.mark("plant_done")
    if signals.signum is not None:
        interrupted = True
    plant_code = plant.returncode if plant is not None else None
    try:
        return _finish(args, mission, out, parts_dir, (plant_part, offboard_part), stats,
                       interactive, code, plant_code, interrupted, signals.signum, timed_out,
                       limit_s)
    finally:
        signals.restore()


def _finish(args, mission, out, parts_dir, parts, stats, interactive, code, plant_code,
            interrupted, signum, timed_out, limit_s) -> int:
    """Merge the parts into `out`, print the review and the one line; the exit code."""
    from aerotool.runlog.log import LogError, merge

    if timed_out:
        why = "--timeout" if args.timeout is not None else "the mission's run limit + start-up"
        _say(f"aerotool fly: stopped by the watchdog: the run did not end within {limit_s:g} s "
             f"of wall clock ({why}); both processes stopped")
    parts = [p for p in parts if p.exists()]
    if not parts:
        if not timed_out:
            _say("aerotool fly: no log was written (both processes failed to start)")
        _rmdir(parts_dir)
        return 128 + signum if interrupted and signum else 1
    try:
        merge(parts, out)
    except (LogError, OSError) as e:
        if not timed_out:
            _say(f"aerotool fly: the log parts in {parts_dir} could not be merged: {e}")
        return 128 + signum if interrupted and signum else 1
    stats.mark("merged")
    for p in parts:
        p.unlink()
    _rmdir(parts_dir)

    from aerotool.review import load_summary, format_summary
    summary = load_summary(out)
    stats.mark("reviewed")
    stats.write(log=str(out), log_bytes=out.stat().st_size)
    try:
        if interactive or not args.quiet:
            print(format_summary(summary))
        print(f"log: {out}", flush=True)
    except OSError:
        pass
    if interrupted:
        return 128 + (signum or signal.SIGINT)
    if timed_out:
        return 1
    if code == 0 and summary.get("completed"):
        return 0
    watchdog = [e for e in summary.get("events", [])
                if e.get("name") == "watchdog" and e.get("source") == "plant"]
    if watchdog:               # the plant's own watchdog ended the run (sitl_plant.watchdog)
        reason = f"the plant's watchdog stopped the run: {watchdog[0]['text']}"
    elif summary.get("outcome_source") == "event":
        reason = summary["outcome"]
    else:                      # no outcome in the log: the offboard died; say how, and what then
        reason = f"the offboard {_how_it_ended(code)}"
        fs = [e for e in summary.get("failsafes", []) if e["source"] == "plant"]
        if fs:
            reason += f"; the plant's failsafe at t = {fs[0]['t_s']:.3f} s: {fs[0]['text']}"
    if plant_code not in (0, None, -signal.SIGTERM) and not watchdog:
        reason += f" (plant exited with code {plant_code})"
    if not reason.startswith("aborted"):
        reason = f"aborted: {reason}"
    _say(f"aerotool fly: mission {reason}")
    return 1


def _rmdir(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:
        pass


def _how_it_ended(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code} without an outcome"


def _watch(offboard, deadline: float, plant, fatal=None):
    """Poll until the offboard exits (its code), the plant dies (the offboard reports the plant's
    loss within 3 s: wait up to 10 s for it; a plant that found its ports taken returns at once),
    `fatal` = (process, why) dies (why(process) is the failure line: PX4 gone in flight), or the
    wall-clock `deadline` (time.monotonic()) passes. Returns (code or None, failure line or None,
    timed_out)."""
    while True:
        code = offboard.poll()
        if code is not None:
            return code, None, False
        if fatal is not None and fatal[0].poll() is not None:
            return None, fatal[1](fatal[0]), False
        if plant.poll() is not None:
            if plant.returncode == px4.EXIT_PORTS_BUSY:
                return None, None, False
            return _wait(offboard, 10.0), None, False
        if time.monotonic() > deadline:
            return None, None, True
        time.sleep(0.05)


def _interrupt(offboard, signals, rest: str) -> int:
    """Ctrl-C / SIGTERM / SIGHUP to fly: the offboard lands on SIGINT and SIGTERM alike and names
    the one it got in the run's outcome ("interrupted (SIGTERM)"); SIGHUP would stop it at once,
    so a hang-up of ours is passed on as SIGINT. A second signal terminates it. Its exit code."""
    _say(f"\naerotool fly: interrupted ({signal.Signals(signals.signum).name}): "
         f"stopping the offboard (land), then {rest}")
    offboard.send_signal(signals.signum if signals.signum in (signal.SIGINT, signal.SIGTERM)
                         else signal.SIGINT)
    try:
        return _wait(offboard, 15.0)
    except KeyboardInterrupt:
        offboard.terminate()
        return _wait(offboard, 5.0)


def _wait(proc: subprocess.Popen, timeout_s: float) -> int:
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            return proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        _wait(proc, 5.0)


# ---------------------------------------------------------------- --autopilot px4
PLANT_LOG_WAIT_S = 20.0
"""--autopilot px4, PX4 failed before flight: how long fly lets the plant start and open its log
part before stopping it (the run's log then exists and is readable), wall s."""


def pick_px4_instance(start: int | None = None) -> int:
    """A free PX4 SITL instance 1..9 (PX4's lock and every port of aerotool.px4sitl.ports_of;
    instances above 9 all send their offboard link to 14549, px4-rc.mavlink)."""
    from aerotool import px4sitl

    if start is None:
        start = 1 + os.getpid() % 9
    for k in range(9):
        n = 1 + (start - 1 + k) % 9
        if px4sitl.instance_free(n):
            return n
    raise RuntimeError("no free PX4 SITL instance 1..9 (PX4's lock /tmp/px4_lock-N or its "
                       "ports are taken by other runs)")


def _run_px4(args, mission, mission_path: Path, build: Path) -> int:
    """`aerotool fly --autopilot px4`: the plant as PX4's simulator, the user's PX4 SITL build,
    then (once PX4's estimator is ready) the offboard on PX4's offboard port. docs/px4.md."""
    from aerotool import px4sitl
    from aerotool.errors import UsageError
    from aerotool.wire.lifeline import PARENT_ENV, preexec_die_with_parent
    from aerotool.wire.perf import Stats

    seed = mission.sensors.seed if args.seed is None else args.seed
    if args.instance is not None and not 1 <= args.instance <= 9:
        raise UsageError(f"--instance {args.instance}: expected 1..9 with --autopilot "
                         f"px4 (PX4 SITL instances above 9 share port 14549)")
    out, parts_dir = log_target(args.log, mission.meta.name)
    px4_dir = out.parent / f"{out.stem}.px4"
    if px4_dir.exists():
        _rmdir(parts_dir)
        raise UsageError(f"{px4_dir}: exists; PX4 runs in a fresh folder next to the log "
                         f"(give another --log)")
    try:
        if args.instance is not None:
            if not px4sitl.instance_free(args.instance):
                _rmdir(parts_dir)
                raise UsageError(f"--instance {args.instance}: PX4 instance {args.instance} "
                                 f"or one of its ports is in use")
            instance = args.instance
        else:
            instance = pick_px4_instance()
    except RuntimeError as e:
        _rmdir(parts_dir)
        raise UsageError(str(e)) from None
    plant_part, offboard_part = parts_dir / "plant.mcap", parts_dir / "offboard.mcap"
    interactive = sys.stderr.isatty() and not args.quiet
    ready_s = args.px4_timeout if args.px4_timeout is not None else px4sitl.READY_TIMEOUT_S
    limit_s = (args.timeout if args.timeout is not None
               else watchdog_s(mission, args.speed if args.realtime else 1.0) + ready_s)
    py = [sys.executable, "-m", "aerotool.cli"]
    mode = ["--realtime", "--speed", repr(args.speed)] if args.realtime else ["--lockstep"]
    plant_cmd = py + ["plant", str(mission_path), "--autopilot", "px4", *mode, "--instance",
                      str(instance), "--seed", str(seed), "--log", str(plant_part), "--quiet"]
    offboard_cmd = py + ["offboard", str(mission_path), "--instance", str(instance), "--log",
                         str(offboard_part), "--log-estimate", "--odometry-rates", "mean"] + ([] if args.realtime else ["--sim-sync"]) + ([] if interactive
                                                                   else ["--quiet"])
    if interactive:
        print(f"aerotool fly: {mission.meta.name} ({mission_path}), PX4 SITL {build} instance "
              f"{instance}, {'real time x' + format(args.speed, 'g') if args.realtime else 'lockstep'}"
              f", seed {seed}", file=sys.stderr)
    stats = Stats("fly")
    env = _child_env(False)                 # no CPU pinning: PX4 and the plant alternate
    env[PARENT_ENV] = str(os.getpid())
    preexec = preexec_die_with_parent(os.getpid())
    signals = _Signals()
    plant = offboard = px4proc = None
    interrupted = timed_out = False
    code = None
    failed = None               # one line: PX4 never ready (exit 2) / PX4 died in flight (1)
    failed_code = 1
    try:
        deadline = time.monotonic() + limit_s
        stats.mark("launch")
        plant = subprocess.Popen(plant_cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                                 env=env, preexec_fn=preexec)
        px4proc = px4sitl.start(build, px4_dir, instance, mission,
                                preexec_die_with_parent(os.getpid(), signal.SIGTERM))

        def alive():
            if px4proc.poll() is not None:
                return (f"PX4 ({build / 'bin' / 'px4'}) exited with code {px4proc.returncode} "
                        f"while starting (console: {px4_dir / 'console.log'})")
            if plant.poll() is not None:
                return (f"the plant exited with code {plant.returncode} before PX4 was ready"
                        + (" (its ports are taken)" if plant.returncode == px4.EXIT_PORTS_BUSY
                           else ""))
            return None
        try:
            o = mission.origin
            px4sitl.wait_ready(instance, ready_s, alive,
                               (o.lat_deg, o.lon_deg, o.alt_amsl_m)
                               if mission.simulator.mocap_rate_hz else None)
        except px4sitl.PX4Error as e:
            failed, failed_code = str(e), 2
        stats.mark("px4_ready")
        if failed is None:
            offboard = subprocess.Popen(offboard_cmd, start_new_session=True,
                                        stdout=subprocess.DEVNULL, env=env, preexec_fn=preexec)
            def px4_died(proc):
                return (f"PX4 exited with code {proc.returncode} in flight "
                        f"(console: {px4_dir / 'console.log'})")
            try:
                code, failed, timed_out = _watch(offboard, deadline, plant, (px4proc, px4_died))
            except KeyboardInterrupt:
                interrupted = True
                code = _interrupt(offboard, signals, "the plant and PX4")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signals.hold()
        stats.mark("offboard_done")
        if offboard is not None and offboard.poll() is None:
            offboard.send_signal(signal.SIGHUP)
            _wait(offboard, 5.0)
        if plant is not None and failed is not None and not interrupted:
            # PX4 failed early: let the plant open its log part first, so the run's log exists
            t_end = time.monotonic() + PLANT_LOG_WAIT_S
            while (plant.poll() is None and not plant_part.exists()
                   and time.monotonic() < t_end):
                time.sleep(0.05)
        if plant is not None:
            _stop(plant)
        px4sitl.stop(px4proc)
        stats.mark("plant_done")
    if signals.signum is not None:
        interrupted = True
    try:
        if failed is not None and not interrupted:
            return _finish_px4_failure(failed, failed_code, out, parts_dir,
                                       (plant_part, offboard_part), px4_dir)
        plant_code = plant.returncode if plant is not None else None
        rc = _finish(args, mission, out, parts_dir, (plant_part, offboard_part), stats,
                     interactive, code, plant_code, interrupted, signals.signum, timed_out,
                     limit_s)
        _say_px4(px4_dir)
        return rc
    finally:
        signals.restore()


def _say_px4(px4_dir: Path) -> None:
    from aerotool import px4sitl

    logs = px4sitl.ulogs(px4_dir)
    try:
        print(f"px4: {px4_dir} (console.log" + (f", ULog {logs[-1].relative_to(px4_dir)}"
                                               if logs else ", no ULog") + ")", flush=True)
    except OSError:
        pass


def _finish_px4_failure(why: str, rc: int, out: Path, parts_dir: Path, parts, px4_dir: Path) -> int:
    """PX4 never got ready (rc 2) or died in flight (rc 1): one line, the parts merged into the
    log (readable), PX4's folder kept."""
    from aerotool.runlog.log import LogError, merge

    _say(f"aerotool fly: {why}")
    parts = [p for p in parts if p.exists()]
    if not parts:
        # neither child opened its log part (PX4 died before the plant was up): fly writes the
        # run's log itself, one /events record naming the failure, so the log always exists
        from aerotool.runlog.log import LogWriter

        part = parts_dir / "fly.mcap"
        try:
            parts_dir.mkdir(parents=True, exist_ok=True)
            with LogWriter(part, source="fly") as w:
                w.event(0, "error", "px4_failed", why)
            parts = [part]
        except (LogError, OSError) as e:
            _say(f"aerotool fly: could not write the log {out}: {e}")
    if parts:
        try:
            merge(parts, out)
            for p in parts:
                p.unlink()
            print(f"log: {out}", flush=True)
        except (LogError, OSError) as e:
            _say(f"aerotool fly: the log parts in {parts_dir} could not be merged: {e}")
    _rmdir(parts_dir)
    _say_px4(px4_dir)
    return rc
