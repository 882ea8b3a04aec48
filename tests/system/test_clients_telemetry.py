"""The first workflows of a PX4 user against `aerotool plant`, with clients we did not write
(issue 12): MAVSDK-Python 3.x asyncio scripts like the official examples (telemetry.py,
takeoff_and_land.py's health wait, all_params.py and the param plugin) and a MAVProxy console
session (mode change, arm, parameter set), each checked on what the plant reports and on its
/truth. The plant is started once, as the README says, nothing configured (tests/clients.py)."""

from __future__ import annotations

import math
import time

import pytest

from clients import FIELD, MavProxy, Plant, flight_of, flown, run_mavsdk3
from aerotool.mission.model import load_mission
from aerotool.wire import px4

MISSION = load_mission(FIELD)             # Plant()'s world (tests/clients.py)
ORIGIN = MISSION.origin

HEALTH_WAIT = """
async def wait_health(drone):
    # takeoff_and_land.py: "Waiting for drone to have a global position estimate..."
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            return health
"""

TELEMETRY_SCRIPT = """
import asyncio
from mavsdk import System
""" + HEALTH_WAIT + """

async def run():
    drone = System()
    await drone.connect(system_address="{system_address}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            print("connected")
            break
    health = await asyncio.wait_for(wait_health(drone), 60)
    print("health", health.is_global_position_ok, health.is_home_position_ok,
          health.is_local_position_ok, health.is_armable)
    async for home in drone.telemetry.home():
        print("home", repr(home.latitude_deg), repr(home.longitude_deg),
              repr(home.absolute_altitude_m), repr(home.relative_altitude_m))
        break
    async for pos in drone.telemetry.position():       # telemetry.py
        print("position", repr(pos.latitude_deg), repr(pos.longitude_deg),
              repr(pos.absolute_altitude_m), repr(pos.relative_altitude_m))
        break
    async for gps in drone.telemetry.gps_info():
        print("gps", gps.num_satellites, gps.fix_type)
        break
    async for raw in drone.telemetry.raw_gps():
        print("raw_gps", repr(raw.hdop), repr(raw.vdop),
              repr(raw.horizontal_uncertainty_m))
        break
    async for in_air in drone.telemetry.in_air():
        print("in_air", in_air)
        break

asyncio.run(run())
"""


def _lines(out: str, key: str) -> list[str]:
    found = [ln.split()[1:] for ln in out.splitlines() if ln.split()[:1] == [key]]
    assert found, f"no {key!r} line in the client's output:\n{out}"
    return found[0]


@flight_of("test_mavsdk_health_home_position_and_gps_like_px4_sitl")
def _telemetry():
    with Plant() as plant:
        out = run_mavsdk3(TELEMETRY_SCRIPT, plant)
    return out, plant.truth()


def test_mavsdk_health_home_position_and_gps_like_px4_sitl():
    out, truth = flown(_telemetry)
    assert _lines(out, "health") == ["True", "True", "True", "True"]
    lat, lon, alt, rel = map(float, _lines(out, "home"))
    # home is where the vehicle rests (the centre of mass on its gear) on [origin]
    z0 = truth[0]["position_ned_m"][2]
    assert lat == pytest.approx(ORIGIN.lat_deg, abs=2e-7)
    assert lon == pytest.approx(ORIGIN.lon_deg, abs=2e-7)
    assert alt == pytest.approx(ORIGIN.alt_amsl_m - z0, abs=0.01)
    lat, lon, alt, rel = map(float, _lines(out, "position"))
    assert lat == pytest.approx(ORIGIN.lat_deg, abs=2e-7)
    assert alt == pytest.approx(ORIGIN.alt_amsl_m - z0, abs=0.01) and abs(rel) < 0.01
    assert _lines(out, "gps") == ["10", "FIX_3D"]
    assert [float(v) for v in _lines(out, "raw_gps")] == pytest.approx([1.0, 1.0, 1.0])
    assert _lines(out, "in_air") == ["False"]
    assert all(not r["collision"] for r in truth)


PARAM_SCRIPT = """
import asyncio
from mavsdk import System
""" + HEALTH_WAIT + """

async def run():
    drone = System()
    await drone.connect(system_address="{system_address}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    all_params = await drone.param.get_all_params()          # all_params.py
    print("ints", len(all_params.int_params), "floats", len(all_params.float_params))
    print("MC_ROLLRATE_P", repr(await drone.param.get_param_float("MC_ROLLRATE_P")))
    print("IMU_GYRO_RATEMAX", await drone.param.get_param_int("IMU_GYRO_RATEMAX"))
    await drone.param.set_param_float("MC_ROLLRATE_P", 0.7)
    print("MC_ROLLRATE_P", repr(await drone.param.get_param_float("MC_ROLLRATE_P")))
    await drone.action.set_takeoff_altitude({takeoff_m})      # sets MIS_TAKEOFF_ALT
    print("takeoff_altitude", repr(await drone.action.get_takeoff_altitude()))
    try:
        await drone.param.get_param_float("NO_SUCH_PARAM")
        print("unknown found")
    except Exception as e:
        print("unknown refused", type(e).__name__)
    await asyncio.wait_for(wait_health(drone), 60)
    await drone.action.arm()                                 # takeoff_and_land.py
    await drone.action.takeoff()
    async def climbed():
        async for pos in drone.telemetry.position():
            if pos.relative_altitude_m > {takeoff_m} - 0.3:
                return pos.relative_altitude_m
    print("climbed", repr(await asyncio.wait_for(climbed(), 40)))
    await drone.action.land()
    async def landed():
        async for armed in drone.telemetry.armed():
            if not armed:
                return
    await asyncio.wait_for(landed(), 60)
    print("landed and disarmed")

asyncio.run(run())
"""


PARAM_TAKEOFF_M = 2.0


@flight_of("test_mavsdk_params_get_set_and_takeoff_altitude_takes_effect")
def _params():
    with Plant() as plant:
        out = run_mavsdk3(PARAM_SCRIPT, plant, timeout_s=150, takeoff_m=PARAM_TAKEOFF_M)
    return out, plant.truth()


@pytest.mark.flight
def test_mavsdk_params_get_set_and_takeoff_altitude_takes_effect():
    from aerotool.sitl_plant.endpoint.parameters import INT32, TABLE
    takeoff_m = PARAM_TAKEOFF_M
    out, truth = flown(_params)
    n_int = sum(1 for p in TABLE if p.type == INT32)
    assert f"ints {n_int} floats {len(TABLE) - n_int}" in out
    rates = [float(ln.split()[1]) for ln in out.splitlines() if ln.startswith("MC_ROLLRATE_P")]
    assert rates == [pytest.approx(MISSION.px4.MC_ROLLRATE_P), pytest.approx(0.7)]
    assert "IMU_GYRO_RATEMAX 500" in out
    assert float(_lines(out, "takeoff_altitude")[0]) == pytest.approx(takeoff_m)
    assert "unknown refused" in out
    assert "landed and disarmed" in out
    # the effect on what really happened: the climb stopped at MIS_TAKEOFF_ALT, not at the
    # mission's 1 m
    z_ground = truth[0]["position_ned_m"][2]
    top = -min(r["position_ned_m"][2] for r in truth)
    assert top == pytest.approx(takeoff_m, abs=0.25)
    assert truth[-1]["position_ned_m"][2] == pytest.approx(z_ground, abs=0.05)
    assert not any(r["collision"] for r in truth)


# Each step: (console command, a predicate on one output line[, repeat]): the command is sent,
# then the session waits for a line the predicate accepts (repeat: the command is sent again
# each second until then: MAVProxy shows its cached value, which the PARAM_VALUE echo updates
# when it arrives). A new workflow step (e.g. helper M's waypoint upload: "wp load
# mission.txt" / "Sent all N waypoints") is one more entry.
def _param_value(name, value):
    def pred(line):
        parts = line.replace(">", " ").split()
        return (name in parts and len(parts) > parts.index(name) + 1
                and _float(parts[parts.index(name) + 1]) == pytest.approx(value, abs=1e-4))
    return pred


def _float(s):
    try:
        return float(s)
    except ValueError:
        return math.nan


MAVPROXY_STEPS = [
    # the parameters first: MAVProxy fetches them all after connecting
    (None, lambda ln: "Received" in ln and "parameters" in ln),
    ("param show MIS_TAKEOFF_ALT", _param_value("MIS_TAKEOFF_ALT",
                                                MISSION.task.takeoff_altitude_m)),
    ("param set MIS_TAKEOFF_ALT 1.6", None),
    ("param show MIS_TAKEOFF_ALT", _param_value("MIS_TAKEOFF_ALT", 1.6), True),
    # a mode change: MAVProxy 1.8.75's "mode LOITER" hands pymavlink a (base, main, sub) tuple
    # for PX4 and fails ("required argument is not a float", on PX4 SITL too), so the session
    # says DO_SET_MODE itself: custom mode, AUTO (4), LOITER (3) -> Hold
    ("long DO_SET_MODE 1 4 3", lambda: _all(lambda ln: "DO_SET_MODE: ACCEPTED" in ln,
                                             lambda ln: "LOITER>" in ln)),
    ("arm throttle", lambda ln: "COMPONENT_ARM_DISARM: ACCEPTED" in ln),
    # AUTO.TAKEOFF (4, 2) climbs to MIS_TAKEOFF_ALT, the value just set
    ("long DO_SET_MODE 1 4 2", lambda: _all(lambda ln: "DO_SET_MODE: ACCEPTED" in ln,
                                             lambda ln: "TAKEOFF>" in ln)),
]


def _all(*preds):
    """A predicate true once every one of `preds` has accepted a line (in any order: the
    HEARTBEAT with the new mode and the COMMAND_ACK may come either way round)."""
    left = list(preds)

    def pred(line):
        for p in list(left):
            if p(line):
                left.remove(p)
        return not left
    return pred


@flight_of("test_mavproxy_session_mode_arm_param_set")
def _mavproxy_session():
    with Plant() as plant:
        mp = MavProxy(plant)
        try:
            # PX4 SITL instance N is system N + 1 (and so is the plant)
            mp.expect(lambda ln: f"Detected vehicle {px4.sitl_sysid(plant.n)}:1" in ln)
            for command, pred, *repeat in MAVPROXY_STEPS:
                if command is not None:
                    mp.send(command)
                if pred is None:
                    continue
                if pred.__code__.co_argcount == 0:      # a factory of a stateful predicate
                    pred = pred()
                if repeat and repeat[0]:
                    end = time.monotonic() + 30.0
                    while True:
                        try:
                            mp.expect(pred, 1.0)
                            break
                        except AssertionError:
                            if time.monotonic() > end:
                                raise
                            mp.send(command)
                else:
                    mp.expect(pred, 60.0)
            # climbing: MAVProxy's own view of GLOBAL_POSITION_INT, then /truth
            from polling import wait_for
            wait_for(lambda: _climbed(mp, 1.4), timeout_s=40.0, what="MAVProxy: the climb",
                     poll_s=0.5)
        finally:
            mp.close()
    return plant.truth()


@pytest.mark.flight
def test_mavproxy_session_mode_arm_param_set():
    truth = flown(_mavproxy_session)
    assert -min(r["position_ned_m"][2] for r in truth) == pytest.approx(1.6, abs=0.25)
    assert not any(r["collision"] for r in truth)


def _climbed(mp: MavProxy, height_m: float) -> bool:
    """Ask MAVProxy for GLOBAL_POSITION_INT and read its relative_alt (mm)."""
    mp.send("status GLOBAL_POSITION_INT")
    line = mp.expect(lambda ln: "GLOBAL_POSITION_INT" in ln and "relative_alt" in ln, 10.0)
    rel = line.split("relative_alt :")[1].split(",")[0]
    return float(rel) / 1000.0 > height_m
