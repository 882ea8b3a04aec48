"""An OffboardClient with no socket traffic of its own: fed datagrams by hand, its outbox read
back (the offboard shell's tests and the parameter tests' offboard half)."""

from __future__ import annotations


def client_and_packer():
    """(client, dialect module, a packer with the plant's ids): the F/T sensor heard."""
    from aerotool.mission.model import default_mission_path, load_mission
    from aerotool.offboard.client import OffboardClient
    from aerotool.wire import dialect, px4

    n = px4.free_instance(60, 300, 3)
    c = OffboardClient(load_mission(default_mission_path()),
                       connect=f"udpin:127.0.0.1:{px4.CLIENT_API_PORT + n}")
    m = dialect.module()
    plant = m.MAVLink(None, srcSystem=px4.PLANT_SYSID, srcComponent=px4.PLANT_COMPID)
    # the F/T sensor device is there (the client answers nothing without it)
    sensor = m.MAVLink(None, srcSystem=px4.FT_SENSOR_SYSID, srcComponent=px4.FT_SENSOR_COMPID)
    c._sensor_datagram(m.MAVLink_heartbeat_message(0, 8, 0, 0, 4, 3).pack(sensor),
                       ("127.0.0.1", 11))
    assert c.link.sensor_heard_wall > 0 and c.sensor_peer == ("127.0.0.1", 11)
    return c, m, plant
