"""The user's PX4 SITL build as `aerotool fly --autopilot px4`'s third child process.

PX4 never enters this repository: `--px4 DIR` (or AEROTOOL_PX4) names the user's own
`px4_sitl_default` build folder (bin/px4, etc/). fly runs it as PX4's docs run an external
simulator's SITL: airframe 10016 (none_iris: simulator_mavlink, motors on PWM_MAIN_FUNC1..4),
`bin/px4 -d -i N -w WORKDIR DIR/etc` in a fresh working folder of the run's log folder, the
mission's airframe as PX4_PARAM_<NAME> environment variables (rcS applies them after the airframe
file: the user's tree and parameter files are never touched). PX4 facts: docs/DEVNOTES.md
"Where PX4's code corrects WIRE.md and the issues" and docs/px4.md "aerotool fly --autopilot px4".

Pure parts (`find_build`, `px4_params`, `px4_env`, `ports_of`) and thin shells (`instance_free`,
`start`, `wait_ready`, `stop`).
"""

from __future__ import annotations

import fcntl
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

AIRFRAME = 10016
"""PX4's 10016_none_iris: a quad X whose simulator is simulator_mavlink (TCP 4560 + N)."""
READY_TIMEOUT_S = 60.0
"""Default wall-clock limit (`--px4-timeout`) for PX4 to start and its estimator to be ready
(HOME_POSITION: a valid global and local position and home set), s."""
STOP_TIMEOUT_S = 10.0
"""SIGINT, then this long for PX4's shutdown (it closes its ULog), then SIGKILL, s."""
LOCK_PATH = "/tmp/px4_lock-{n}"
"""PX4's per-instance server lock (platforms/posix/src/px4/common/main.cpp: LOCK_FILE_PATH,
an fcntl F_WRLCK while the server runs)."""
HOME_POSITION_ID = 242
HEARTBEAT_ID = 0
GPS_GLOBAL_ORIGIN_ID = 49


class PX4Error(Exception):
    """PX4 could not be started or never got ready (one line; exit 2 before flight)."""


def find_build(arg: str | None, environ=os.environ) -> Path:
    """The PX4 SITL build folder from `--px4` or AEROTOOL_PX4; PX4Error (one line) when it is
    missing or is not a px4_sitl_default build (bin/px4 executable, etc/init.d-posix/rcS)."""
    src = "--px4" if arg else "AEROTOOL_PX4"
    raw = arg or environ.get("AEROTOOL_PX4", "")
    if not raw:
        raise PX4Error("--autopilot px4: expected --px4 DIR or AEROTOOL_PX4 naming your PX4 SITL "
                       "build (a px4_sitl_default folder holding bin/px4 and etc/)")
    d = Path(raw).expanduser()
    if not d.is_dir():
        raise PX4Error(f"{src} {raw}: not a folder; expected a px4_sitl_default build folder "
                       f"holding bin/px4 and etc/")
    exe = d / "bin" / "px4"
    if not exe.is_file() or not os.access(exe, os.X_OK):
        raise PX4Error(f"{src} {raw}: no executable bin/px4 there; expected a px4_sitl_default "
                       f"build folder (e.g. PX4-Autopilot/build/px4_sitl_default)")
    if not (d / "etc" / "init.d-posix" / "rcS").is_file():
        raise PX4Error(f"{src} {raw}: no etc/init.d-posix/rcS there; expected a "
                       f"px4_sitl_default build folder (bin/px4 and its etc/)")
    return d.resolve()


def ports_of(n: int) -> list[tuple[int, int]]:
    """(port, socket type) fly and PX4 SITL instance N bind: the simulator TCP 4560 + N, PX4's
    onboard 14580 + N, GCS 18570 + N, payload 14280 + N, gimbal 13030 + N (px4-rc.mavlink),
    the offboard's 14540 + N and the F/T sensor's 15540 / 15580 + N."""
    tcp, udp = socket.SOCK_STREAM, socket.SOCK_DGRAM
    return [(4560 + n, tcp), (14580 + n, udp), (18570 + n, udp), (14280 + n, udp),
            (13030 + n, udp), (14540 + n, udp), (15540 + n, udp), (15580 + n, udp)]


def instance_free(n: int) -> bool:
    """No PX4 server holds instance N's lock and none of its ports is taken."""
    try:
        fd = os.open(LOCK_PATH.format(n=n), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return False
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.lockf(fd, fcntl.LOCK_UN)
    except OSError:
        return False
    finally:
        os.close(fd)
    for port, kind in ports_of(n):
        s = socket.socket(socket.AF_INET, kind)
        try:
            s.bind(("0.0.0.0" if kind == socket.SOCK_DGRAM else "127.0.0.1", port))
        except OSError:
            return False
        finally:
            s.close()
    return True


def px4_params(mission) -> dict:
    """The PX4 parameters fly gives PX4 (name -> int | float): the mission's airframe
    (mission.airframe.px4_airframe_params: CA_*, PWM_MAIN_FUNCi, THR_MDL_FAC, MPC_THR_HOVER), its
    `[px4]` gains, and what a PX4 flown by the offboard in SITL needs: the offboard-loss action
    and timeout of `[plant]` (COM_OBL_RC_ACT 5 Hold / 4 Land, COM_OF_LOSS_T), no RC and no GCS
    (COM_RC_IN_MODE 4, NAV_RCL_ACT 0, NAV_DLL_ACT 0), the rate loop at least at the simulator's
    IMU rate (IMU_GYRO_RATEMAX)."""
    import dataclasses

    from aerotool.mission.airframe import px4_airframe_params

    out: dict = {}
    for f in dataclasses.fields(mission.px4):
        out[f.name] = getattr(mission.px4, f.name)
    out.update(px4_airframe_params(mission))
    out["IMU_GYRO_RATEMAX"] = max(int(out.get("IMU_GYRO_RATEMAX", 0)),
                                  int(mission.simulator.imu_rate_hz))
    if mission.simulator.imu_rate_hz > 250:       # rcS's 250; above it PX4 skipped answers
        out["IMU_INTEG_RATE"] = int(mission.simulator.imu_rate_hz)
    p = mission.plant
    out["COM_OBL_RC_ACT"] = 4 if p.failsafe_action == "land" else 5
    out["COM_OF_LOSS_T"] = float(p.offboard_loss_timeout_s)
    out["COM_RC_IN_MODE"] = 4
    out["NAV_RCL_ACT"] = 0
    out["NAV_DLL_ACT"] = 0
    if mission.simulator.mocap_rate_hz:
        out.update(MOCAP_EKF2)
    return out


MOCAP_EKF2 = {
    "EKF2_EV_CTRL": 11,       # external vision: horizontal position, vertical position, yaw
    "EKF2_HGT_REF": 3,        # height reference: vision
    "EKF2_GPS_CTRL": 0,       # GPS not fused (it still reports: SYS_HAS_GPS's check)
    "EKF2_BARO_CTRL": 0,      # baro not fused
    "EKF2_EV_DELAY": 0.0,     # simulator_mavlink stamps the sample on arrival (lockstep: exact)
    "EKF2_EVP_NOISE": 0.01,   # ev_pos_control.cpp: the variance's floor is 0.01 m anyway
    "EKF2_EVA_NOISE": 0.05,
    "EKF2_EVP_GATE": 30.0,    # innovation gate, SD: the plant's touch-down spikes (20 g) clip
    #                           PX4's +-16 g accelerometer, its velocity then runs off and a
    #                           5-SD gate on 1 cm would reject the mocap for good
}
"""EKF2 with `[simulator] mocap_rate_hz` on: fuse the mocap ODOMETRY (external vision) as its
position, height and yaw source, as a lab does; the global origin is set by fly
(SET_GPS_GLOBAL_ORIGIN = the mission's [origin]), so PX4's local frame is the mission's."""


EKF2_LAG_MARGIN_US = 20_000
"""The EKF2 lag behind PX4's clock a mocap rate must survive, us: lockstep waits only for work
queues with work queued, so EKF2 may process IMU sample N after PX4's clock reached N + lag;
measured 0-8 ms on the shared 2-core machine (ULog ekf2_timestamps.visual_odometry_timestamp_rel),
2.5 x that here."""


def mocap_rate_error(mission) -> str | None:
    """One line when `[simulator] mocap_rate_hz` is a rate PX4's EKF2 (fly's EKF2 parameters,
    PX4's EKF2_PREDICT_US 10 ms and EKF2_DELAY_MAX 200 ms) cannot buffer: for some phase it stops
    vision fusion once EKF2 trails PX4's clock by less than EKF2_LAG_MARGIN_US
    (aerotool.ekf2_ev); None when it can, or with no mocap."""
    from aerotool import ekf2_ev

    sim = mission.simulator
    if not sim.mocap_rate_hz:
        return None
    period_us = 1_000_000 // int(sim.mocap_rate_hz)
    imu_us = 1_000_000 // int(sim.imu_rate_hz)
    lag = ekf2_ev.safe_lag_us(period_us, imu_us, ev_delay_ms=MOCAP_EKF2["EKF2_EV_DELAY"],
                              limit_us=EKF2_LAG_MARGIN_US)
    if lag >= EKF2_LAG_MARGIN_US:
        return None
    ok = next((hz for hz in range(int(sim.mocap_rate_hz) - 1, 0, -1)
               if sim.imu_rate_hz % hz == 0 and ekf2_ev.safe_lag_us(
                   1_000_000 // hz, imu_us, ev_delay_ms=MOCAP_EKF2["EKF2_EV_DELAY"],
                   limit_us=EKF2_LAG_MARGIN_US) >= EKF2_LAG_MARGIN_US), 0)
    return (f"[simulator] mocap_rate_hz: PX4's EKF2 (20-sample vision buffer, 10 ms updates) "
            f"stops fusing {sim.mocap_rate_hz} Hz vision once it trails PX4's clock by "
            f"{(lag + imu_us) / 1000:g} ms (it must survive {EKF2_LAG_MARGIN_US / 1000:g} ms); "
            f"expected at most {ok} Hz with --autopilot px4")


def _fmt(v) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def px4_env(mission, environ=os.environ) -> dict:
    """PX4's environment: the caller's, minus any PX4_PARAM_* / PX4_SIM* of its own, plus the
    airframe (PX4_SYS_AUTOSTART) and PX4_PARAM_<NAME> for every `px4_params` entry."""
    env = {k: v for k, v in environ.items()
           if not k.startswith(("PX4_PARAM_", "PX4_SIM", "PX4_SYS_AUTOSTART", "PX4_HOME_"))}
    env["PX4_SYS_AUTOSTART"] = str(AIRFRAME)
    for name, value in px4_params(mission).items():
        env[f"PX4_PARAM_{name}"] = _fmt(value)
    return env


def start(build: Path, workdir: Path, instance: int, mission, preexec=None) -> subprocess.Popen:
    """PX4 in `workdir` (made fresh; console.log there), its own session."""
    workdir = Path(workdir).resolve()      # PX4 runs in it: a relative -w would nest
    workdir.mkdir(parents=True, exist_ok=False)
    console = open(workdir / "console.log", "wb")
    try:
        return subprocess.Popen(
            [str(build / "bin" / "px4"), "-d", "-i", str(instance), "-w", str(workdir),
             str(build / "etc")],
            cwd=workdir, env=px4_env(mission), stdin=subprocess.DEVNULL, stdout=console,
            stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=preexec)
    finally:
        console.close()


def wait_ready(instance: int, timeout_s: float, alive, origin=None) -> None:
    """Listen where PX4 instance N sends its onboard link (UDP 14540 + N) until a HOME_POSITION
    comes from its system (N + 1): PX4 streams it only with home set from a valid position
    (HOME_POSITION.hpp: home.valid_hpos). `alive()` returns None while everything runs, else the
    one-line reason to give up. PX4Error when the time is up or `alive` says so.

    `origin` (lat_deg, lon_deg, alt_amsl_m), for a PX4 without GPS fusion (mocap): sent as
    SET_GPS_GLOBAL_ORIGIN every second from this socket until home is set (EKF2.cpp
    VEHICLE_CMD_SET_GPS_GLOBAL_ORIGIN). Sending from UDP 14540 + N makes that address PX4's
    partner on the link (mavlink_receiver.cpp: the first localhost sender), the one the offboard
    then uses."""
    from aerotool.wire import dialect

    sysid = instance + 1
    mod = dialect.module()
    parser = mod.MAVLink(None)
    parser.robust_parsing = True
    sender = mod.MAVLink(None, srcSystem=255, srcComponent=190)
    last_sent = -1e9
    origin_set = False
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("0.0.0.0", 14540 + instance))
    except OSError as e:
        sock.close()
        raise PX4Error(f"cannot listen on UDP 14540+{instance} for PX4: {e.strerror}") from None
    sock.settimeout(0.2)
    t0 = time.monotonic()
    heard = False
    try:
        while True:
            why = alive()
            if why:
                raise PX4Error(why)
            waited = time.monotonic() - t0
            if origin is not None and not origin_set and waited - last_sent >= 1.0:
                last_sent = waited
                from aerotool.mission.geo import e7_round
                msg = mod.MAVLink_set_gps_global_origin_message(
                    sysid, e7_round(origin[0]), e7_round(origin[1]),
                    int(round(origin[2] * 1000.0)), 0)
                try:
                    sock.sendto(msg.pack(sender), ("127.0.0.1", 14580 + instance))
                    sender.seq = (sender.seq + 1) % 256
                except OSError:
                    pass            # PX4's mavlink not up yet
            if waited > timeout_s:
                raise PX4Error(
                    f"PX4 SITL instance {instance} " + (
                        "never reported home (HOME_POSITION: estimator with a valid local and "
                        "global position)" if heard else
                        f"sent no HEARTBEAT on UDP {14540 + instance}")
                    + f" within {timeout_s:g} s (wall, --px4-timeout)")
            try:
                data, _ = sock.recvfrom(65535)
            except (socket.timeout, BlockingIOError, InterruptedError):
                continue
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - a bad datagram is no answer
                msgs = []
            for m in msgs:
                if m.get_srcSystem() != sysid or m.get_srcComponent() != 1:
                    continue
                mid = m.get_msgId()
                if mid == HEARTBEAT_ID:
                    heard = True
                elif mid == HOME_POSITION_ID:
                    return
                elif mid == GPS_GLOBAL_ORIGIN_ID:
                    origin_set = True          # PX4 sends it when its EKF origin changes
    finally:
        sock.close()


def stop(proc: subprocess.Popen | None) -> int | None:
    """SIGINT (PX4 shuts down and closes its ULog), SIGKILL after STOP_TIMEOUT_S. Exit code."""
    if proc is None:
        return None
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except OSError:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except OSError:
                proc.kill()
            proc.wait()
    return proc.returncode


def ulogs(workdir: Path) -> list[Path]:
    """PX4's ULogs of the run (logger: <workdir>/log/<date>/<time>.ulg)."""
    return sorted((workdir / "log").glob("*/*.ulg"))
