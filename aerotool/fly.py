"""`aerotool fly [MISSION]`: the SITL plant and the offboard controller as two OS processes on
loopback, lockstep by default, one MCAP per run, then the review summary.

Exit codes: 0 the mission completed; 1 it aborted (escape, collision, failsafe, lost link), with
the reason on one line; 2 bad usage or a bad mission file; 130 interrupted (Ctrl-C), the log is
still written.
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

from wirelog import px4

MAX_INSTANCE = 10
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
    run's, from the log: one line per run, not one per process). In lockstep both pin themselves to one CPU (PERFORMANCE.md
    rule 4: lockstep has no parallelism; a cross-CPU wake-up costs ~80 us) once their start-up
    is done (wirelog.perf.pin_from_env), so that the two start-ups still use every CPU."""
    env = dict(os.environ)
    env["AEROTOOL_OUTCOME_REPORTER"] = "fly"     # the offboard leaves the outcome line to us
    if lockstep:
        try:
            env["AEROTOOL_PIN_CPU"] = str(min(os.sched_getaffinity(0)))
        except (AttributeError, OSError):
            pass
    return env


def run(args) -> int:
    from aerotool.errors import UsageError
    from mission.model import default_mission_path, load_mission

    mission_path = Path(args.mission) if args.mission else default_mission_path()
    mission = load_mission(mission_path)           # a bad file: one line, exit 2 (cli.py)
    if args.speed <= 0:
        raise UsageError(f"--speed: expected a factor > 0, got {args.speed:g}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed: expected an integer >= 0, got {args.seed}")
    seed = mission.sensors.seed if args.seed is None else args.seed
    out = Path(args.log) if args.log else default_log_path(mission.meta.name)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--log {out}: cannot create its folder: {e.strerror}") from None
    instance = args.instance if args.instance is not None else pick_instance()
    parts_dir = out.parent / f".{out.stem}.parts"
    parts_dir.mkdir(parents=True, exist_ok=True)
    plant_part, offboard_part = parts_dir / "plant.mcap", parts_dir / "offboard.mcap"
    interactive = sys.stderr.isatty() and not args.quiet

    py = [sys.executable, "-m", "aerotool.cli"]
    mode = ["--realtime", "--speed", repr(args.speed)] if args.realtime else ["--lockstep"]
    plant_cmd = py + ["plant", str(mission_path), *mode, "--instance", str(instance),
                      "--seed", str(seed), "--log", str(plant_part), "--quiet"]
    offboard_cmd = py + ["offboard", str(mission_path), "--instance", str(instance),
                         "--log", str(offboard_part)] + ([] if interactive else ["--quiet"])
    if interactive:
        print(f"aerotool fly: {mission.meta.name} ({mission_path}), "
              f"{'real time x' + format(args.speed, 'g') if args.realtime else 'lockstep'}, "
              f"seed {seed}, instance {instance}", file=sys.stderr)

    # Own sessions: the terminal's Ctrl-C reaches only us, and we stop the children in order.
    from wirelog.perf import Stats
    stats = Stats("fly")
    env = _child_env(not args.realtime)
    stats.mark("launch")
    plant = subprocess.Popen(plant_cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                             env=env)
    offboard = subprocess.Popen(offboard_cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                                env=env)
    interrupted = False
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        try:
            while True:
                code = offboard.poll()
                if code is not None:
                    break
                if plant.poll() is not None:
                    # the plant died first: the offboard reports it within 3 s (plant loss)
                    code = _wait(offboard, 10.0)
                    break
                time.sleep(0.05)
        except KeyboardInterrupt:
            interrupted = True
            print("\naerotool fly: interrupted: stopping the offboard (land), then the plant",
                  file=sys.stderr)
            offboard.send_signal(signal.SIGINT)
            try:
                code = _wait(offboard, 15.0)
            except KeyboardInterrupt:
                offboard.terminate()
                code = _wait(offboard, 5.0)
        if not interrupted and code not in (0, 1) and plant.poll() is None:
            # the offboard died without an outcome (killed, crashed): the plant goes on alone,
            # as a real vehicle would, and its offboard-loss failsafe flies into the log
            p = mission.plant
            grace_s = p.lockstep_timeout_s + p.offboard_loss_timeout_s + FAILSAFE_TAIL_S
            try:
                plant.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                pass
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGINT, previous)
        stats.mark("offboard_done")
        _stop(plant)
        stats.mark("plant_done")
    plant_code = plant.returncode

    from wirelog.log import merge
    parts = [p for p in (plant_part, offboard_part) if p.exists()]
    if not parts:
        print("aerotool fly: no log was written (both processes failed to start)", file=sys.stderr)
        return 1
    merge(parts, out)
    stats.mark("merged")
    for p in parts:
        p.unlink()
    try:
        parts_dir.rmdir()
    except OSError:
        pass

    from aerotool.review import load_summary, format_summary
    summary = load_summary(out)
    stats.mark("reviewed")
    stats.write(log=str(out), log_bytes=out.stat().st_size)
    if interactive or not args.quiet:
        print(format_summary(summary))
    print(f"log: {out}")
    if interrupted:
        return 130
    if code == 0:
        return 0
    if summary.get("outcome_source") == "event":
        reason = summary["outcome"]
    else:                      # no outcome in the log: the offboard died; say how, and what then
        reason = f"the offboard {_how_it_ended(code)}"
        fs = [e for e in summary.get("failsafes", []) if e["source"] == "plant"]
        if fs:
            reason += f"; the plant's failsafe at t = {fs[0]['t_s']:.3f} s: {fs[0]['text']}"
    if plant_code not in (0, None, -signal.SIGTERM):
        reason += f" (plant exited with code {plant_code})"
    if not reason.startswith("aborted"):
        reason = f"aborted: {reason}"
    print(f"aerotool fly: mission {reason}", file=sys.stderr)
    return 1


def _how_it_ended(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code} without an outcome"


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
