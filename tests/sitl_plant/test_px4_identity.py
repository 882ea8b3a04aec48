"""The plant's identity as PX4 SITL's (issue 21 item 4): system id = instance + 1,
AUTOPILOT_VERSION as Mavlink::send_autopilot_capabilities fills it (less what the plant does not
implement), REQUEST_PROTOCOL_VERSION answered, MAV_SYS_ID."""

from __future__ import annotations

from plant_link import mav_mod, serve
from aerotool.wire import px4, wire


def test_system_id_autopilot_version_and_protocol_version():
    with serve() as (srv, cl, n):
        hb, _ = cl.until(lambda m: m.get_type() == "HEARTBEAT")
        assert hb.get_srcSystem() == n % 255 + 1 == srv.sysid
        ack, _ = cl.command(512, 148.0)                       # REQUEST_MESSAGE(AUTOPILOT_VERSION)
        assert ack is not None and ack.result == 0
        av, _ = cl.until(lambda m: m.get_type() == "AUTOPILOT_VERSION")
        assert av.get_srcSystem() == srv.sysid
        assert av.capabilities == wire.PX4_CAPABILITIES & ~(wire.CAP_FTP
                                                            | wire.CAP_FLIGHT_TERMINATION)
        assert wire.PX4_CAPABILITIES == 59647                    # what PX4 SITL sends
        assert av.capabilities & wire.CAP_SET_POSITION_TARGET_LOCAL_NED
        assert av.board_version == 1 and av.os_sw_version & 0xFF == 0xFF
        assert list(av.uid2) == [srv.sysid - 1] + [0] * 17
        assert av.uid == wire.PLANT_UID + srv.sysid - 1
        ack, _ = cl.command(519)                               # REQUEST_PROTOCOL_VERSION
        assert ack is not None and ack.result == 0
        pv, _ = cl.until(lambda m: m.get_type() == "PROTOCOL_VERSION")
        assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 203)
        assert srv.params.get("MAV_SYS_ID") == srv.sysid
        # a command to another system id is not ours (PX4: target_system check)
        ack, _ = cl.command(512, 148.0, target=(srv.sysid % 255 + 1, 1), timeout=0.5)
        assert ack is None


def test_sitl_sysid_wraps_inside_mavlink_s_range():
    assert [px4.sitl_sysid(k) for k in (0, 1, 9, 254, 255, 300)] == [1, 2, 10, 255, 1, 46]


def test_the_plant_without_a_mission_is_px4_sitl_s_open_field_running_until_stopped():
    """`aerotool plant` with no mission (issue 21): mission/field.toml (the wall 1 km away, PX4's
    COM_OBL_RC_ACT default) and no run limit: it runs until stopped, as PX4 SITL does."""
    import aerotool.sitl_plant.main as M
    from aerotool.mission.model import field_mission_path, load_mission
    from aerotool.sitl_plant.endpoint import PlantServer

    seen = {}

    class Fake(PlantServer):
        def __init__(self, mission, **kw):
            seen["mission"], seen["run_limit"] = mission, kw.get("run_limit")
            raise KeyboardInterrupt          # stop before binding anything

    real = M.PlantServer if hasattr(M, "PlantServer") else None
    import aerotool.sitl_plant.endpoint as E
    orig = E.PlantServer
    E.PlantServer = Fake
    try:
        import argparse
        p = argparse.ArgumentParser()
        M.add_arguments(p)
        try:
            M.run(p.parse_args(["--instance", "77"]))
        except KeyboardInterrupt:
            pass
    finally:
        E.PlantServer = orig
    assert real is None or real is orig
    field = load_mission(field_mission_path())
    assert seen["mission"].surface.point_ned_m == field.surface.point_ned_m
    assert seen["mission"].surface.point_ned_m[0] >= 1000.0
    assert seen["run_limit"] is False
    srv = orig(field, instance=px4.free_instance(90, 490, 7), run_limit=False)
    try:
        assert srv._run_limit_us > 10 ** 15                # no simulated-time limit
    finally:
        srv.close()
