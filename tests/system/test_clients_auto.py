"""The first AUTO workflows a PX4 user runs, with MAVSDK-Python's asyncio API, against
`aerotool plant` (tests/clients.py): what MAVSDK-Python's examples/takeoff_and_land.py, goto.py and
mission.py do, shortened (no fixed sleeps: each script waits for what it needs), each checked on the
plant's /truth.

The examples first wait for `health.is_global_position_ok and is_home_position_ok`; the plant's
global position (GLOBAL_POSITION_INT, GPS_RAW_INT, SYS_STATUS GPS bits) is helper G's part of
issue 12, so until that is merged these scripts skip that wait (WAIT_HEALTH below) and wait for
the connection and a successful arm instead.
"""

from __future__ import annotations

import math

import pytest

from clients import FIELD, MavProxy, Plant, flight_of, flown, run_mavsdk3
from aerotool.mission.model import load_mission
from aerotool.sitl_plant.navigator import NavParams, default_projection

MISSION = load_mission(FIELD)             # Plant()'s world (tests/clients.py)
PROJ = default_projection(MISSION)
TAKEOFF_ALT_M = NavParams.of_mission(MISSION).MIS_TAKEOFF_ALT

WAIT_HEALTH = """
    async for health in drone.telemetry.health():
        if health.is_global_position_ok and health.is_home_position_ok:
            break
"""
HEALTH_READY = True       # GLOBAL_POSITION_INT & co. are on main (helper G)

PRELUDE = """
import asyncio, math, sys
from mavsdk import System
from mavsdk.action import ActionError
from mavsdk.telemetry import FlightMode


async def connect():
    drone = System(port={grpc_port})     # its own mavsdk_server port (default 50051 is shared)
    await drone.connect(system_address="{system_address}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    {health}
    return drone


async def arm(drone):
    for _ in range(50):                 # the plant's estimate is valid 1 s after boot
        try:
            await drone.action.arm()
            return
        except ActionError:
            await asyncio.sleep(0.2)
    raise SystemExit("could not arm")


async def wait_mode(drone, mode, timeout_s):
    async def w():
        async for m in drone.telemetry.flight_mode():
            if m == mode:
                return
    await asyncio.wait_for(w(), timeout_s)


async def wait_disarmed(drone, timeout_s):
    async def w():
        async for a in drone.telemetry.armed():
            if not a:
                return
    await asyncio.wait_for(w(), timeout_s)


async def wait_near(drone, n, e, tol_m, timeout_s):
    # until LOCAL_POSITION_NED is within tol_m of (n, e) horizontally and nearly still
    async def w():
        async for pv in drone.telemetry.position_velocity_ned():
            p, v = pv.position, pv.velocity
            if (math.hypot(p.north_m - n, p.east_m - e) < tol_m
                    and math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.1):
                return
    await asyncio.wait_for(w(), timeout_s)
"""


def _free_tcp_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _script(body: str) -> str:
    """The prelude + body; each script gets its own gRPC port for its mavsdk_server: every
    MAVSDK 3 System() starts one on 50051 by default, and a second client (another test, an
    orphaned server of a killed one) on that port would talk to the wrong vehicle, or none."""
    health = WAIT_HEALTH.strip().replace("\n", "\n    ") if HEALTH_READY else "pass"
    return (PRELUDE.replace("{health}", health).replace("{grpc_port}", str(_free_tcp_port()))
            + body)


def _ground_z(truth) -> float:
    return truth[0]["position_ned_m"][2]


TAKEOFF_AND_LAND = """
async def main():
    drone = await connect()
    alt = await drone.action.get_takeoff_altitude()
    print("takeoff_alt", alt)
    await arm(drone)
    await drone.action.takeoff()
    await wait_mode(drone, FlightMode.HOLD, 20.0)     # take-off done: PX4 holds
    await drone.action.land()
    await wait_disarmed(drone, 30.0)                  # landed, auto-disarm (COM_DISARM_LAND)
    print("done")

asyncio.run(main())
"""


@flight_of("test_takeoff_and_land_reaches_mis_takeoff_alt_lands_and_disarms")
def _takeoff_and_land():
    with Plant() as plant:
        out = run_mavsdk3(_script(TAKEOFF_AND_LAND), plant)
    return out, plant.truth()


@pytest.mark.flight
def test_takeoff_and_land_reaches_mis_takeoff_alt_lands_and_disarms():
    out, truth = flown(_takeoff_and_land)
    assert "done" in out
    alt = float(out.split("takeoff_alt", 1)[1].split()[0])
    assert alt == pytest.approx(TAKEOFF_ALT_M)
    zs = [r["position_ned_m"][2] for r in truth]
    assert -min(zs) == pytest.approx(alt, abs=0.1)      # the plant's takeoff: CoM height
    end = truth[-1]["position_ned_m"]
    assert end[2] == pytest.approx(_ground_z(truth), abs=0.05)          # back on the ground
    assert max(math.hypot(r["position_ned_m"][0], r["position_ned_m"][1]) for r in truth) < 0.2
    assert not any(r["collision"] for r in truth)


GOTO = """
async def main():
    drone = await connect()
    async for home in drone.telemetry.home():
        break
    print("home_alt", home.absolute_altitude_m)
    await arm(drone)
    await drone.action.takeoff()
    await wait_mode(drone, FlightMode.HOLD, 20.0)
    await drone.action.goto_location({lat}, {lon}, home.absolute_altitude_m + {up}, {yaw})
    await wait_near(drone, {n}, {e}, 0.2, 30.0)
    print("arrived")
    await drone.action.land()
    await wait_disarmed(drone, 30.0)
    print("done")

asyncio.run(main())
"""


GOTO_NEU = (-3.0, -2.0, 2.0)     # north, east (m), up from home (m)


@flight_of("test_goto_location_flies_to_the_point_and_holds_there")
def _goto():
    n, e, up = GOTO_NEU
    lat, lon, _ = PROJ.to_global((n, e, 0.0))
    with Plant() as plant:
        out = run_mavsdk3(_script(GOTO), plant, lat=repr(lat), lon=repr(lon), up=up, yaw=0,
                          n=n, e=e)
    return out, plant.truth()


@pytest.mark.flight
def test_goto_location_flies_to_the_point_and_holds_there():
    n, e, up = GOTO_NEU
    lat, lon, _ = PROJ.to_global((n, e, 0.0))
    out, truth = flown(_goto)
    assert "done" in out
    home_alt = float(out.split("home_alt", 1)[1].split()[0])
    z_target = PROJ.to_ned(lat, lon, home_alt + up)[2]       # the altitude asked for, as NED z
    # it got there (the script waited for 0.2 m: PX4's smoothing creeps in the last decimetres,
    # TrajMath's braking speed is proportional to the distance there), at the altitude asked for
    near = [r for r in truth if math.hypot(r["position_ned_m"][0] - n,
                                           r["position_ned_m"][1] - e) < 0.2]
    assert near and near[0]["position_ned_m"][2] == pytest.approx(z_target, abs=0.1)
    assert near[-1]["t_s"] - near[0]["t_s"] > 0.5          # ... and held there until the land
    assert truth[-1]["position_ned_m"][0] == pytest.approx(n, abs=0.3)    # landed below it
    assert truth[-1]["position_ned_m"][1] == pytest.approx(e, abs=0.3)
    assert not any(r["collision"] for r in truth)


MISSION_FLIGHT = """
from mavsdk.mission import MissionItem, MissionPlan


def item(lat, lon, rel_alt_m, fly_through):
    return MissionItem(lat, lon, rel_alt_m, 2.0, fly_through, float("nan"), float("nan"),
                       MissionItem.CameraAction.NONE, float("nan"), float("nan"), 0.5,
                       float("nan"), float("nan"), MissionItem.VehicleAction.NONE)


async def main():
    drone = await connect()
    plan = MissionPlan([item(*w) for w in {waypoints}])
    await drone.mission.set_return_to_launch_after_mission(True)
    await drone.mission.upload_mission(plan)
    back = await drone.mission.download_mission()
    print("downloaded", len(back.mission_items))
    for a, b in zip(back.mission_items, plan.mission_items):
        assert abs(a.latitude_deg - b.latitude_deg) < 1e-7, (a, b)
        assert abs(a.longitude_deg - b.longitude_deg) < 1e-7, (a, b)
        assert abs(a.relative_altitude_m - b.relative_altitude_m) < 1e-3, (a, b)
    await arm(drone)
    await drone.mission.start_mission()

    async def finished():
        async for p in drone.mission.mission_progress():
            print("progress", p.current, p.total)
            if await drone.mission.is_mission_finished():
                return
    await asyncio.wait_for(finished(), 60.0)
    print("finished")
    await wait_mode(drone, FlightMode.RETURN_TO_LAUNCH, 10.0)
    print("rtl")
    await wait_disarmed(drone, 60.0)                  # RTL lands, auto-disarm
    print("done")

asyncio.run(main())
"""


WAYPOINTS_NED = [(-2.0, 0.0, 2.0, True), (-2.0, -2.5, 2.5, False), (0.0, -2.5, 2.0, True)]
"""north, east (m), up from home (m), fly through"""


@flight_of("test_mission_upload_fly_rtl_and_land_visits_every_waypoint")
def _mission_flight():
    wps = []
    for n, e, up, through in WAYPOINTS_NED:
        lat, lon, _ = PROJ.to_global((n, e, 0.0))
        wps.append((lat, lon, up, through))
    with Plant() as plant:
        out = run_mavsdk3(_script(MISSION_FLIGHT), plant, timeout_s=150.0,
                          waypoints=repr(wps))
    return out, plant.truth()


@pytest.mark.flight
def test_mission_upload_fly_rtl_and_land_visits_every_waypoint():
    out, truth = flown(_mission_flight)
    assert "downloaded 3" in out and "finished" in out and "rtl" in out and "done" in out, out
    home_z = _ground_z(truth)
    for n, e, up, _ in WAYPOINTS_NED:           # each waypoint within its acceptance radius (0.5 m)
        target = (n, e, home_z - up)
        best = min(math.hypot(r["position_ned_m"][0] - n, r["position_ned_m"][1] - e)
                   + 0.0 * abs(r["position_ned_m"][2] - target[2]) for r in truth)
        assert best < 0.5, (target, best)
        at = min(truth, key=lambda r: math.dist(r["position_ned_m"], target))
        assert at["position_ned_m"][2] == pytest.approx(target[2], abs=0.8)  # NAV_MC_ALT_RAD
    end = truth[-1]["position_ned_m"]                  # RTL: back home, on the ground
    assert math.hypot(end[0], end[1]) < 0.3
    assert end[2] == pytest.approx(home_z, abs=0.05)
    speeds = [math.hypot(*r["velocity_ned_m_s"][:2]) for r in truth]
    assert max(speeds) < 2.0 + 0.3                     # DO_CHANGE_SPEED 2 m/s
    assert not any(r["collision"] for r in truth)


# ------------------------------------------------------------------------ MAVProxy
def _wpl_rows(path):
    rows = []
    for ln in path.read_text().splitlines()[1:]:
        f = ln.split("\t")
        rows.append((int(f[0]), int(f[2]), int(f[3]), float(f[8]), float(f[9]), float(f[10])))
    return rows


@flight_of("test_mavproxy_wp_load_uploads_a_qgc_wpl_file_and_wp_save_reads_it_back")
def _mavproxy_wp():
    """MAVProxy's `wp load` of a QGC WPL file, then `wp save`: (sent, loaded rows, saved
    rows)."""
    from polling import wait_for
    points = [(0, 16, 0.0, 0.0, 488.0), (3, 22, None, None, 2.0), (3, 16, -2.0, 0.0, 2.0),
              (3, 16, -2.0, -2.0, 2.5), (3, 21, None, None, 0.0)]
    with Plant() as plant:
        src = plant.dir / "mission.waypoints"
        lines = ["QGC WPL 110"]
        for i, (frame, cmd, n, e, alt) in enumerate(points):
            lat, lon = (0.0, 0.0) if n is None else PROJ.to_global((n, e, 0.0))[:2]
            lines.append("\t".join(str(v) for v in (
                i, 1 if i == 0 else 0, frame, cmd, 0, 0, 0, 0, f"{lat:.7f}", f"{lon:.7f}", alt,
                1)))
        src.write_text("\n".join(lines) + "\n")
        mp = MavProxy(plant)
        try:
            wait_for(lambda: mp.seen("Detected vehicle"), 60.0, "MAVProxy seeing the plant")
            mp.send(f"wp load {src}")
            wait_for(lambda: mp.seen("Got MISSION_ACK: TYPE_MISSION: ACCEPTED"), 20.0,
                     "the upload's MISSION_ACK")
            back = plant.dir / "back.waypoints"
            mp.send(f"wp save {back}")
            wait_for(lambda: back.exists() and mp.seen("Saved 5 waypoints to"), 20.0,
                     "the download saved")
        finally:
            mp.close()
    return mp.seen("Sent all 5 waypoints"), _wpl_rows(src), _wpl_rows(back)


def test_mavproxy_wp_load_uploads_a_qgc_wpl_file_and_wp_save_reads_it_back():
    sent, up, down = flown(_mavproxy_wp)
    assert sent
    assert len(down) == 5
    for a, b in zip(up, down):
        # PX4 sends global items back in the _INT frames (GLOBAL 0 -> 5, RELATIVE_ALT 3 -> 6)
        assert b[1] == {0: 5, 3: 6}[a[1]] and b[2] == a[2]
        # (MAVProxy's wp save writes 6 decimals: 0.5e-6 deg)
        assert b[3] == pytest.approx(a[3], abs=6e-7) and b[4] == pytest.approx(a[4], abs=6e-7)
        assert b[5] == pytest.approx(a[5], abs=1e-4)
