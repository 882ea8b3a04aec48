"""MAVSDK-Python's offboard examples (asyncio API, mavsdk 3.x) fly the plant (issue 12).

Each script does what examples/offboard_attitude.py, offboard_velocity_ned.py,
offboard_velocity_body.py and offboard_position_ned.py do (arm, start offboard on the ground with
a neutral setpoint, fly the example's setpoints, stop offboard or land), with the examples' sleeps
shortened, against `aerotool plant` in real time; the outcome is checked on the plant's /truth.
The vehicle's world: the default mission with its wall moved 50 m away (the examples fly 5-10 m).

The examples wait for `is_global_position_ok and is_home_position_ok`; these scripts wait for
`is_local_position_ok` (the global-position telemetry is another branch's work, issue 12).
"""

from __future__ import annotations

import math

import pytest

from clients import Plant, flight_of, flown, run_mavsdk3


MISSION_TEXT = """
[surface]
kind = "plane"
point_ned_m = [50.0, 0.0, 0.0]
normal_ned = [-1.0, 0.0, 0.0]
"""

PROLOGUE = """
import asyncio, math, sys, time
from mavsdk import System
from mavsdk.offboard import {imports}, OffboardError

async def wait_local(drone):
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for health in drone.telemetry.health():
        if health.is_local_position_ok and health.is_armable:
            break

def free_port():
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

async def run():
    drone = System(port=free_port())     # its own mavsdk_server (not 50051: others may run)
    await drone.connect(system_address="{system_address}")
    await asyncio.wait_for(wait_local(drone), 30)
    await drone.action.arm()
"""

EPILOGUE = """
asyncio.run(asyncio.wait_for(run(), 80))
"""


def _fly(body: str, imports: str) -> tuple[list[dict], str]:
    import tempfile
    from pathlib import Path
    tmp = Path(tempfile.mkdtemp(prefix="aerotool-offboard-"))
    mission = tmp / "far_wall.toml"
    mission.write_text(MISSION_TEXT)
    script = PROLOGUE.replace("{imports}", imports) + MARK + body + EPILOGUE
    with Plant(str(mission), tmp) as plant:
        out = run_mavsdk3(script, plant, timeout_s=100.0)
    return plant.truth(), out


def _yaw_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _roll_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))


def _after(truth, t_s):
    return [r for r in truth if r["t_s"] >= t_s]


def _mark(out: str, name: str) -> float:
    """The plant time (s) a script line `MARK name <t>` printed (from the telemetry)."""
    for line in out.splitlines():
        if line.startswith(f"MARK {name} "):
            return float(line.split()[2])
    raise AssertionError(f"no MARK {name} in:\n{out}")


MARK = """
    async def mark(name):
        async for o in drone.telemetry.odometry():
            print("MARK", name, o.time_usec * 1e-6, flush=True)
            break
"""


POSITION_NED = """
    await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    for name, sp, wait in (("up", (0.0, 0.0, -3.0, 0.0), 8), ("north", (3.0, 0.0, -3.0, 90.0), 6),
                           ("west", (3.0, -4.0, -3.0, 90.0), 6)):
        await drone.offboard.set_position_ned(PositionNedYaw(*sp))
        await asyncio.sleep(wait)
        await mark(name)
    await drone.offboard.stop()
    await drone.action.land()
    async for in_air in drone.telemetry.in_air():
        if not in_air:
            break
    await mark("landed")
"""


@flight_of("test_offboard_position_ned")
def _position_ned():
    return _fly(POSITION_NED, "PositionNedYaw")


@pytest.mark.flight
def test_offboard_position_ned():
    """offboard_position_ned.py: climb to 5 m... here 3 m, then 3 m north, then 4 m west (the
    example's 5 m north, 10 m east in a shorter test), each reached on /truth."""
    truth, out = flown(_position_ned)
    at = {r["t_s"]: r for r in truth}
    times = sorted(at)

    def state_at(t_s):
        return at[min(times, key=lambda t: abs(t - t_s))]

    for name, target, yaw in (("up", (0.0, 0.0, -3.0), 0.0), ("north", (3.0, 0.0, -3.0), 90.0),
                              ("west", (3.0, -4.0, -3.0), 90.0)):
        r = state_at(_mark(out, name))
        err = math.dist(r["position_ned_m"], target)
        assert err < 0.3, f"{name}: {r['position_ned_m']} is {err:.2f} m from {target}"
        assert abs(_yaw_deg(r["quaternion_wxyz"]) - yaw) < 5.0
    end = state_at(_mark(out, "landed"))
    assert end["position_ned_m"][2] > -0.2                                # back on the ground
    assert math.dist(end["position_ned_m"][:2], (3.0, -4.0)) < 0.5          # where it landed
    assert not any(r["collision"] for r in truth)


VELOCITY_NED = """
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
    await asyncio.sleep(5)
    await mark("up")
    await drone.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
    await asyncio.sleep(4)
    await mark("north")
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 180.0))
    await asyncio.sleep(3)
    await mark("stop")
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 180.0))
    async for in_air in drone.telemetry.in_air():
        if not in_air:
            break
    await mark("down")
    await drone.offboard.stop()
"""


@flight_of("test_offboard_velocity_ned")
def _velocity_ned():
    return _fly(VELOCITY_NED, "VelocityNedYaw")


def test_offboard_velocity_ned():
    """offboard_velocity_ned.py: up at 2 m/s, north at 2 m/s facing east, then down at 1 m/s
    (shortened) until landed; the commanded velocities are flown on /truth."""
    truth, out = flown(_velocity_ned)
    t_up, t_north, t_stop, t_down = (_mark(out, n) for n in ("up", "north", "stop", "down"))

    def window(t0, t1):
        return [r for r in truth if t0 <= r["t_s"] <= t1]

    # with SIH's drag (2 N at 2 m/s, docs/drag.md) PX4's velocity PID reaches the commanded
    # speed through its integrator (MPC_*_VEL_I_ACC): 1.7-1.8 m/s after 4-5 s, as on PX4 SIH
    climb = [-r["velocity_ned_m_s"][2] for r in window(t_up - 0.5, t_up)]
    assert 1.55 < climb[0] <= climb[-1] < 2.1, (climb[0], climb[-1])
    north = window(t_north - 0.5, t_north)
    vn = [r["velocity_ned_m_s"][0] for r in north]
    assert 1.55 < vn[0] <= vn[-1] < 2.1, (vn[0], vn[-1])
    assert all(abs(r["velocity_ned_m_s"][2]) < 0.3 for r in north)
    assert abs(_yaw_deg(north[-1]["quaternion_wxyz"]) - 90.0) < 5.0
    stop = window(t_stop - 0.5, t_stop)
    assert all(math.hypot(*r["velocity_ned_m_s"]) < 0.3 for r in stop)
    assert abs(abs(_yaw_deg(stop[-1]["quaternion_wxyz"])) - 180.0) < 5.0
    descent = [r for r in window(t_stop + 2.0, t_down) if r["position_ned_m"][2] < -0.5]
    assert descent and all(abs(r["velocity_ned_m_s"][2] - 1.0) < 0.3 for r in descent)
    assert _after(truth, t_down)[0]["position_ned_m"][2] > -0.2


VELOCITY_BODY = """
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0))
    await asyncio.sleep(5)
    await mark("climb")
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(2)
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 30.0))
    await asyncio.sleep(3)
    await mark("circle0")
    await asyncio.sleep(3)
    await mark("circle1")
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(3)
    await mark("stop")
    await drone.offboard.stop()
    await drone.action.land()
    async for in_air in drone.telemetry.in_air():
        if not in_air:
            break
"""


@flight_of("test_offboard_velocity_body")
def _velocity_body():
    return _fly(VELOCITY_BODY, "VelocityBodyYawspeed")


def test_offboard_velocity_body():
    """offboard_velocity_body.py: climb while turning at 60 deg/s, then forward at 2 m/s in the
    body frame while turning at 30 deg/s (a circle), then stop; checked on /truth."""
    truth, out = flown(_velocity_body)
    t_climb, t_c0, t_c1, t_stop = (_mark(out, n) for n in ("climb", "circle0", "circle1",
                                                           "stop"))

    def window(t0, t1):
        return [r for r in truth if t0 <= r["t_s"] <= t1]

    # (after PX4's take-off ramp, 3 s, whose wound-up vertical integral unwinds for seconds)
    climb = window(t_climb - 0.5, t_climb)
    assert all(abs(r["velocity_ned_m_s"][2] + 1.0) < 0.3 for r in climb)
    assert all(abs(math.degrees(r["body_rates_frd_rad_s"][2]) - 60.0) < 10.0 for r in climb)
    circle = window(t_c0, t_c1)
    for r in circle:
        vn, ve, _ = r["velocity_ned_m_s"]
        # forward at 2 m/s (1.6-1.7 m/s against SIH's drag through PX4's slow velocity
        # integrator in a turning frame; 2.0 +- 0.05 without drag) ...
        assert 1.5 < math.hypot(vn, ve) < 2.3
        heading = math.degrees(math.atan2(ve, vn))
        yaw = _yaw_deg(r["quaternion_wxyz"])
        # ... along the nose, lagging it (PX4 rotates a body velocity by the heading when it
        # arrives; the velocity loop follows the turning setpoint about 0.6 s late: 20 deg)
        assert abs((heading - yaw + 180.0) % 360.0 - 180.0) < 25.0
    turned = _yaw_deg(circle[-1]["quaternion_wxyz"]) - _yaw_deg(circle[0]["quaternion_wxyz"])
    assert (turned + 180.0) % 360.0 - 180.0 == pytest.approx(30.0 * (t_c1 - t_c0), abs=15.0)
    assert math.hypot(*window(t_stop - 0.5, t_stop)[-1]["velocity_ned_m_s"]) < 0.3


ATTITUDE = """
    await drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
    await drone.offboard.start()
    for name, att in (("climb", (0.0, 0.0, 0.0, 0.6)), ("right", (30.0, 0.0, 0.0, 0.5)),
                      ("left", (-30.0, 0.0, 0.0, 0.5)), ("level", (0.0, 0.0, 0.0, 0.45))):
        await drone.offboard.set_attitude(Attitude(*att))
        await asyncio.sleep(1.0)
        await mark(name)
    await drone.offboard.stop()
    await drone.action.land()          # (the descent from the climb is not waited for: 20 s)
    await mark("land")
"""


@flight_of("test_offboard_attitude")
def _attitude():
    return _fly(ATTITUDE, "Attitude")


def test_offboard_attitude():
    """offboard_attitude.py: thrust 0.7 level (climbs), roll 30 deg right, roll 30 deg left,
    level (each held 1 s here, 2 s in the example), then land; the attitudes on /truth."""
    truth, out = flown(_attitude)
    marks = {n: _mark(out, n) for n in ("climb", "right", "left", "level", "land")}

    def last_before(t_s):
        return [r for r in truth if r["t_s"] <= t_s][-1]

    assert last_before(marks["climb"])["position_ned_m"][2] < -0.5               # it climbed
    for name, roll in (("right", 30.0), ("left", -30.0), ("level", 0.0)):
        r = last_before(marks[name])
        assert _roll_deg(r["quaternion_wxyz"]) == pytest.approx(roll, abs=3.0), name
        assert abs(_yaw_deg(r["quaternion_wxyz"])) < 5.0
    assert not any(r["collision"] for r in truth)     # (landing: test_clients_auto's workflow)
