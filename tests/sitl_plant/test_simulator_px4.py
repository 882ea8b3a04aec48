"""The plant as the simulator of the user's real PX4 SITL build (AEROTOOL_PX4 = a
px4_sitl_default build folder holding bin/px4 and etc/); skipped without it (CI has no PX4).

PX4 runs airframe 10016 (none_iris: simulator_mavlink, motors on PWM_MAIN_FUNC1..4) in a
fresh working folder, gets this mission's airframe parameters (mission.airframe.
px4_airframe_params) over MAVLink, arms and takes off through its own estimator and controllers,
flying the plant's physics in lockstep; the plant's /truth must show the climb, and PX4's
estimate (its local origin set to [origin]) must agree with the truth within 0.3 m on average."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aerotool.mission import airframe as AF
from aerotool.mission.model import parse_mission
from aerotool.wire import px4

PX4_DIR = os.environ.get("AEROTOOL_PX4")
pytestmark = pytest.mark.skipif(
    not PX4_DIR, reason="AEROTOOL_PX4 is not set (the folder of a px4_sitl_default build with "
                        "bin/px4 and etc/)")

CLI = [sys.executable, "-m", "aerotool.cli"]
MISSION = "[simulator]\nreply_timeout_s = 20.0\n"


def _free_instance(start: int) -> int:
    # px4-rc.mavlink: instances above 9 all send their offboard link to 14549
    for n in range(start, 10):
        ok = True
        for port, kind in ((px4.SIMULATOR_TCP_PORT + n, socket.SOCK_STREAM),
                           (14580 + n, socket.SOCK_DGRAM), (18570 + n, socket.SOCK_DGRAM)):
            s = socket.socket(socket.AF_INET, kind)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                ok = False
            finally:
                s.close()
        if ok and px4.ports_free(n):
            return n
    raise RuntimeError("no free instance")


def start_px4(build: Path, workdir: Path, instance: int, log) -> subprocess.Popen:
    """PX4 SITL as a user starts it for an external simulator (PX4_SIM_MODEL=none_iris)."""
    workdir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PX4_SIM_MODEL="none_iris")
    return subprocess.Popen([str(build / "bin" / "px4"), "-i", str(instance), "-d",
                             str(build / "etc")], cwd=workdir, env=env, stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True)


def _wait(conn, kind: str, cond, timeout_s: float):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.5)
        if m is not None and cond(m):
            return m
    return None


def test_real_px4_arms_and_takes_off_on_the_plant(tmp_path):
    from pymavlink import mavutil

    build = Path(PX4_DIR)
    assert (build / "bin" / "px4").exists(), f"{build}/bin/px4 missing"
    n = _free_instance(1)
    mission = tmp_path / "m.toml"
    mission.write_text(MISSION)
    m = parse_mission(MISSION)
    plant_log = tmp_path / "plant.mcap"
    plant = subprocess.Popen(CLI + ["plant", str(mission), "--autopilot", "px4", "--instance",
                                    str(n), "--log", str(plant_log), "--quiet"],
                             stderr=subprocess.PIPE, text=True)
    px4_out = open(tmp_path / "px4.out", "w")
    proc = start_px4(build, tmp_path / "px4", n, px4_out)
    conn = None
    try:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + n}",
                                          source_system=255, source_component=190)
        hb = _wait(conn, "HEARTBEAT", lambda h: h.get_srcSystem() == n + 1 and h.autopilot == 12,
                   120)
        assert hb is not None, (tmp_path / "px4.out").read_text()[-3000:]
        conn.target_system, conn.target_component = n + 1, 1
        # PWM_MAIN_FUNCi only at PX4's start (10016 sets 101..104 already): set at run time,
        # even to the same value, PX4's pwm_out_sim stops its outputs for good
        params = {k: v for k, v in AF.px4_airframe_params(m).items()
                  if not k.startswith("PWM_MAIN_FUNC")}
        params.update({"NAV_RCL_ACT": 0, "NAV_DLL_ACT": 0, "COM_RC_IN_MODE": 4})
        for name, value in params.items():
            ptype = (mavutil.mavlink.MAV_PARAM_TYPE_INT32 if isinstance(value, int)
                     else mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            conn.param_set_send(name, float(value), ptype)
            time.sleep(0.02)
        pos = _wait(conn, "LOCAL_POSITION_NED", lambda p: abs(p.z) < 0.5, 120)
        assert pos is not None, "no local position from PX4's estimator"
        # PX4's local origin onto the plant's NED origin (else the first GPS fix's noise)
        o = m.origin
        conn.mav.set_gps_global_origin_send(n + 1, int(round(o.lat_deg * 1e7)),
                                            int(round(o.lon_deg * 1e7)),
                                            int(round(o.alt_amsl_m * 1000)))
        deadline = time.monotonic() + 120
        armed = False
        while time.monotonic() < deadline and not armed:
            conn.mav.command_long_send(n + 1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                       0, 1, 0, 0, 0, 0, 0, 0)
            h = _wait(conn, "HEARTBEAT", lambda h: h.get_srcSystem() == n + 1, 2)
            armed = h is not None and bool(h.base_mode & 128)
        assert armed, "PX4 did not arm"
        # param7 NaN: MIS_TAKEOFF_ALT (2.5 m) above home (param7 is an altitude AMSL)
        conn.mav.command_long_send(n + 1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0,
                                   float("nan"), float("nan"), float("nan"), float("nan"))
        up = _wait(conn, "LOCAL_POSITION_NED", lambda p: p.z < -2.0, 120)
        assert up is not None, "PX4 did not climb to 2 m"
        est = []                         # PX4's estimate in the hover: (t_ms, x, y, z)
        deadline = time.monotonic() + 8.0
        while time.monotonic() < deadline:
            p = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if p is not None:
                est.append((p.time_boot_ms, p.x, p.y, p.z))
    finally:
        if conn is not None:
            conn.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        px4_out.close()
        try:
            _, err = plant.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            plant.kill()
            _, err = plant.communicate()
    # PX4 gone: the plant says so in one line and exits 1; its log shows the true climb
    assert plant.returncode == 1 and "PX4 closed the simulator connection" in err, err
    from aerotool.runlog.log import read_log

    truth = {rec.t_ns // 1_000_000: rec.message["position_ned_m"]
             for rec in read_log(plant_log, topics=["/truth"])}
    assert min(p[2] for p in truth.values()) < -1.8
    # PX4's estimate (its clock = the plant's) against the plant's truth, metres
    pairs = [(e, truth[e[0]]) for e in est if e[0] in truth]
    assert len(pairs) > 20
    for k in range(3):
        mean = sum(e[1 + k] - t[k] for e, t in pairs) / len(pairs)
        assert abs(mean) < 0.3, (k, mean)
